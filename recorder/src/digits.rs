//! Decimal digits into a byte buffer, for the encoders that run once per frame.

/// `value` in decimal, appended to `out`.
pub(crate) fn push_decimal(out: &mut Vec<u8>, mut value: u64) {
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
        for value in [0, 7, 10, 255, 1_000_000, u64::MAX] {
            let mut out = Vec::new();
            super::push_decimal(&mut out, value);
            assert_eq!(out, value.to_string().into_bytes());
        }
    }
}
