//! Physical values to wire counts: rounding to the nearest count, saturating at the count
//! type's range, NaN to 0.
//!
//! `f64::round` is a libm call on the baseline x86-64 target (no SSE4.1), and every PDO of
//! every cycle is rounded; this rounds with a truncation and a comparison instead, with the
//! same result (halves away from zero).

/// `value` rounded to the nearest integer (halves away from zero), saturated to `i64`.
#[inline]
pub fn round_to_i64(value: f64) -> i64 {
    // `as` saturates and maps NaN to 0.
    let truncated = value as i64;
    let fraction = value - truncated as f64;
    if fraction >= 0.5 {
        truncated.saturating_add(1)
    } else if fraction <= -0.5 {
        truncated.saturating_sub(1)
    } else {
        truncated
    }
}

/// `value` in counts of `counts_per_unit`, rounded and saturated to `[min, max]`.
#[inline]
pub fn to_counts(value: f64, counts_per_unit: f64, min: i64, max: i64) -> i64 {
    round_to_i64(value * counts_per_unit).clamp(min, max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_like_f64_round_across_signs_and_halves() {
        let mut x = -1000.0;
        while x <= 1000.0 {
            assert_eq!(round_to_i64(x), x.round() as i64, "{x}");
            x += 0.125;
        }
        for x in [0.49999999999999994, -0.49999999999999994, 2.5, -2.5, 1e15 + 0.5, 4503599627370497.0] {
            assert_eq!(round_to_i64(x), x.round() as i64, "{x}");
        }
    }

    #[test]
    fn saturates_and_maps_nan_to_zero() {
        assert_eq!(round_to_i64(f64::NAN), 0);
        assert_eq!(round_to_i64(1e300), i64::MAX);
        assert_eq!(to_counts(1e12, 1e3, i64::from(i32::MIN), i64::from(i32::MAX)), i64::from(i32::MAX));
    }
}
