//! Decimal digits into a byte buffer, for the encoders that run once per frame.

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

/// The decimal digits of each byte value followed by `,`, padded to four bytes, and how many
/// of them are the digits and comma: a byte list is written by whole 4-byte stores.
static BYTES_COMMA: [([u8; 4], u8); 256] = {
    let mut table = [([0u8; 4], 0u8); 256];
    let mut value = 0;
    while value < 256 {
        let (digits, len) = BYTES[value];
        let mut entry = [0u8; 4];
        let mut i = 0;
        while i < len as usize {
            entry[i] = digits[i];
            i += 1;
        }
        entry[i] = b',';
        table[value] = (entry, len + 1);
        value += 1;
    }
    table
};

/// `bytes` as a JSON array of numbers (`[0,17,255]`), appended to `out` in one copy.
#[inline]
pub(crate) fn push_byte_array(out: &mut Vec<u8>, bytes: &[u8]) {
    // 8 bytes of "255," and the brackets: 34; more bytes go through the slow path.
    let mut text = [0u8; 40];
    if bytes.len() > 8 {
        out.push(b'[');
        for (i, byte) in bytes.iter().enumerate() {
            if i > 0 {
                out.push(b',');
            }
            push_decimal(out, u64::from(*byte));
        }
        out.push(b']');
        return;
    }
    text[0] = b'[';
    let mut at = 1;
    for &byte in bytes {
        let (entry, len) = BYTES_COMMA[usize::from(byte)];
        text[at..at + 4].copy_from_slice(&entry);
        at += usize::from(len);
    }
    // The last comma, if any, becomes the closing bracket.
    let end = if bytes.is_empty() { 1 } else { at - 1 };
    text[end] = b']';
    out.extend_from_slice(&text[..=end]);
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

/// `value`'s upper-case hex digits, zero-padded to `digits` (at most 8), appended in one copy.
#[inline]
pub(crate) fn push_hex(out: &mut Vec<u8>, value: u32, digits: usize) {
    let mut text = [0u8; 8];
    for (place, slot) in text[..digits].iter_mut().rev().enumerate() {
        *slot = HEX_DIGITS[((value >> (4 * place)) & 0xF) as usize];
    }
    out.extend_from_slice(&text[..digits]);
}

/// `bytes` as upper-case hex pairs (candump's data field), appended in one copy.
#[inline]
pub(crate) fn push_hex_bytes(out: &mut Vec<u8>, bytes: &[u8]) {
    let mut text = [0u8; 16];
    if bytes.len() > 8 {
        for &byte in bytes {
            push_hex(out, u32::from(byte), 2);
        }
        return;
    }
    for (pair, &byte) in text.chunks_exact_mut(2).zip(bytes) {
        pair[0] = HEX_DIGITS[usize::from(byte >> 4)];
        pair[1] = HEX_DIGITS[usize::from(byte & 0xF)];
    }
    out.extend_from_slice(&text[..2 * bytes.len()]);
}

/// `value` in decimal, appended to `out`.
#[inline]
pub(crate) fn push_decimal(out: &mut Vec<u8>, mut value: u64) {
    if let Ok(byte) = u8::try_from(value) {
        let (digits, len) = &BYTES[usize::from(byte)];
        out.extend_from_slice(&digits[..usize::from(*len)]);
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
    out.extend_from_slice(&digits[at..]);
}

#[cfg(test)]
mod tests {
    #[test]
    fn byte_arrays_are_json_arrays() {
        for bytes in [&[][..], &[0], &[255, 0, 17], &[9, 99, 100, 255, 1, 2, 3, 4], &[1; 12]] {
            let mut out = b"x".to_vec();
            super::push_byte_array(&mut out, bytes);
            let expected = format!("x{}", serde_json::to_string(bytes).unwrap());
            assert_eq!(String::from_utf8(out).unwrap(), expected);
        }
    }

    #[test]
    fn six_digits_are_zero_padded() {
        for value in [0, 7, 42, 999, 10_000, 123_456, 999_999] {
            assert_eq!(super::six_digits(value), format!("{value:06}").as_bytes());
        }
    }

    #[test]
    fn hex_is_upper_case_and_zero_padded() {
        let mut out = Vec::new();
        super::push_hex(&mut out, 0x1A, 3);
        super::push_hex(&mut out, 0x1234_ABCD, 8);
        super::push_hex_bytes(&mut out, &[0x00, 0x0F, 0xF0, 0xFF]);
        super::push_hex_bytes(&mut out, &[0xAB; 9]);
        assert_eq!(String::from_utf8(out).unwrap(), format!("01A1234ABCD000FF0FF{}", "AB".repeat(9)));
    }

    #[test]
    fn writes_like_display() {
        for value in (0..=1000).chain([65_535, 1_000_000, u64::MAX]) {
            let mut out = Vec::new();
            super::push_decimal(&mut out, value);
            assert_eq!(out, value.to_string().into_bytes());
        }
    }
}
