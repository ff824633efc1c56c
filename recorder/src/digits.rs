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
    fn writes_like_display() {
        for value in (0..=1000).chain([65_535, 1_000_000, u64::MAX]) {
            let mut out = Vec::new();
            super::push_decimal(&mut out, value);
            assert_eq!(out, value.to_string().into_bytes());
        }
    }
}
