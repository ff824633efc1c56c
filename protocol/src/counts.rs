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

/// An angle as the wire carries a heading: in (−π, π]. A heading that has turned many times
/// (a robot circling for an hour passes 2147 rad, the most an i32 of µrad holds) would
/// otherwise saturate, and the reader, which unwraps against its own estimate, would see the
/// robot stop turning. NaN stays NaN.
#[inline]
pub fn wrapped_angle_rad(angle_rad: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if (-PI..=PI).contains(&angle_rad) {
        return angle_rad;
    }
    let wrapped = (angle_rad + PI).rem_euclid(TAU) - PI;
    if wrapped == -PI { PI } else { wrapped }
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
    fn a_heading_that_has_turned_for_an_hour_is_wrapped_not_saturated() {
        use std::f64::consts::{PI, TAU};
        for turns in [0.0, 1.0, 341.0, 342.0, -500.0, 1e5] {
            for angle in [0.0, 0.3, -2.9, 3.1] {
                let heading = angle + turns * TAU;
                let wrapped = wrapped_angle_rad(heading);
                assert!(wrapped > -PI && wrapped <= PI, "{heading} -> {wrapped}");
                assert!((wrapped - angle).abs() < 1e-6 * (1.0 + turns.abs()), "{heading} -> {wrapped}, not {angle}");
            }
        }
        assert_eq!(wrapped_angle_rad(-PI), -PI);
        assert_eq!(wrapped_angle_rad(3.0 * PI), PI);
        assert!(wrapped_angle_rad(f64::NAN).is_nan());
        // Inside the range it is the identity, bit for bit.
        assert_eq!(wrapped_angle_rad(2.5).to_bits(), 2.5f64.to_bits());
    }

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
