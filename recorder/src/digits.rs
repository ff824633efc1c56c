//! Decimal and hex digits into a byte buffer, for the candump lines written once per frame.

/// "0" to "255", for data bytes: most numbers written are bytes.
static BYTES: [([u8; 3], u8); 256] = {
    let mut table = [([0u8; 3], 0u8); 256];
    let mut value = 0;
    while value < 256 {
        let (hundreds, tens, ones) = ((value / 100) as u8, (value / 10 % 10) as u8, (value % 10) as u8);
        table[value] = if value >= 100 {
            ([b'0' + hundreds, b'0' + tens, b'0' + ones], 3)
        } else if value >= 10 {
            ([b'0' + tens, b'0' + ones, 0], 2)
        } else {
            ([b'0' + ones, 0, 0], 1)
        };
        value += 1;
    }
    table
};

/// A short text built in place: the per-frame encoders write a line or a message here and
/// hand it on in one copy, each constant piece a fixed-size store rather than a growing
/// vector's call.
pub(crate) struct Text<const N: usize> {
    bytes: [u8; N],
    len: usize,
}

impl<const N: usize> Text<N> {
    pub(crate) fn new() -> Self {
        Self { bytes: [0; N], len: 0 }
    }

    /// # Panics
    /// When the text outgrows `N`: the callers size `N` for their longest output.
    #[inline(always)]
    pub(crate) fn put(&mut self, piece: &[u8]) {
        self.bytes[self.len..self.len + piece.len()].copy_from_slice(piece);
        self.len += piece.len();
    }

    #[inline(always)]
    pub(crate) fn put_byte(&mut self, byte: u8) {
        self.bytes[self.len] = byte;
        self.len += 1;
    }

    /// `value` in decimal.
    #[inline]
    pub(crate) fn put_decimal(&mut self, mut value: u64) {
        if let Ok(byte) = u8::try_from(value) {
            let (digits, len) = BYTES[usize::from(byte)];
            self.put(&digits[..usize::from(len)]);
            return;
        }
        let mut digits = [0u8; 20];
        let mut at = digits.len();
        loop {
            at -= 1;
            digits[at] = b'0' + (value % 10) as u8;
            value /= 10;
            if value == 0 {
                break;
            }
        }
        self.put(&digits[at..]);
    }

    /// `value`'s upper-case hex digits, zero-padded to `digits` (at most 8).
    #[inline]
    pub(crate) fn put_hex(&mut self, value: u32, digits: usize) {
        for place in (0..digits).rev() {
            self.put_byte(HEX_DIGITS[((value >> (4 * place)) & 0xF) as usize]);
        }
    }

    /// At most eight bytes as upper-case hex pairs (candump's data field).
    #[inline]
    pub(crate) fn put_hex_bytes(&mut self, bytes: &[u8]) {
        for &byte in bytes.iter().take(8) {
            self.put(&[HEX_DIGITS[usize::from(byte >> 4)], HEX_DIGITS[usize::from(byte & 0xF)]]);
        }
    }

    pub(crate) fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }
}

/// "00" to "99".
static PAIRS: [[u8; 2]; 100] = {
    let mut table = [[0u8; 2]; 100];
    let mut value = 0;
    while value < 100 {
        table[value] = [b'0' + (value / 10) as u8, b'0' + (value % 10) as u8];
        value += 1;
    }
    table
};

/// `value` (below 1 000 000) as exactly six digits, zero-padded: a timestamp's microseconds.
#[inline]
pub(crate) fn six_digits(value: u32) -> [u8; 6] {
    let value = value.min(999_999) as usize;
    let (high, mid, low) = (PAIRS[value / 10_000], PAIRS[value / 100 % 100], PAIRS[value % 100]);
    [high[0], high[1], mid[0], mid[1], low[0], low[1]]
}

const HEX_DIGITS: &[u8; 16] = b"0123456789ABCDEF";

#[cfg(test)]
mod tests {
    #[test]
    fn six_digits_are_zero_padded() {
        for value in [0, 7, 42, 999, 10_000, 123_456, 999_999] {
            assert_eq!(super::six_digits(value), format!("{value:06}").as_bytes());
        }
    }

    #[test]
    fn hex_is_upper_case_and_zero_padded() {
        let mut text = super::Text::<40>::new();
        text.put_hex(0x1A, 3);
        text.put_hex(0x1234_ABCD, 8);
        text.put_hex_bytes(&[0x00, 0x0F, 0xF0, 0xFF]);
        assert_eq!(text.as_bytes(), b"01A1234ABCD000FF0FF");
    }

    #[test]
    fn text_decimals_write_like_display() {
        for value in (0..=1000).chain([65_535, 1_000_000, u64::MAX]) {
            let mut text = super::Text::<24>::new();
            text.put_decimal(value);
            assert_eq!(text.as_bytes(), value.to_string().as_bytes());
        }
    }
}
