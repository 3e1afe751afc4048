//! Integer requantisation and input quantisation: the arithmetic that must give the same bits on
//! the host and on a Cortex-M4F.
//!
//! Rounding rule: **round half away from zero** on an exact 64-bit product (not TFLite's
//! doubling-high-multiply, which rounds twice). With `acc` the int32 accumulator, `m` the int32
//! multiplier and `n` the right shift,
//!
//! `rescale(acc, m, n) = sign(acc·m) · ⌊(|acc·m| + 2^(n−1)) / 2^n⌋`   (for n = 0: `acc·m`)
//!
//! which is `acc · m / 2^n` rounded to the nearest integer, ties away from zero. `|acc| < 2^31` and
//! `0 < m < 2^31` keep `|acc·m| + 2^(n−1)` below 2^63, so nothing overflows.

/// `acc · multiplier / 2^shift`, rounded half away from zero (see the module docs).
/// `shift` above 62 is treated as 62 (the loader refuses such blobs anyway).
pub fn rescale(acc: i32, multiplier: i32, shift: u32) -> i64 {
    let shift = shift.min(62);
    let product = i64::from(acc) * i64::from(multiplier);
    let half = (1i64 << shift) >> 1;
    let magnitude = (product.unsigned_abs() + half as u64) >> shift;
    // `magnitude` < 2^62: the cast is exact.
    let magnitude = magnitude as i64;
    if product < 0 {
        -magnitude
    } else {
        magnitude
    }
}

/// Requantise an accumulator to int8: `zero_point + rescale(acc, multiplier, shift)`, clamped to
/// `[zero_point, 127]` — the lower bound is real 0, which fuses the ReLU that follows every
/// requantised layer.
pub fn requantize_relu(acc: i32, multiplier: i32, shift: u32, zero_point: i32) -> i8 {
    let value = rescale(acc, multiplier, shift).saturating_add(i64::from(zero_point));
    // Clamped into [zero_point, 127] ⊂ [-128, 127], so the cast is exact.
    value.clamp(i64::from(zero_point), 127) as i8
}

/// Quantise one input value: `clamp(round(x / scale) + zero_point, −128, 127)`, rounding half away
/// from zero. NaN maps to the zero point (real 0). With the suggested `scale = 1/252, zero_point = −126`, the values
/// 0, 0.25, 0.5, 0.75, 1 map exactly to −126, −63, 0, 63, 126.
pub fn quantize_input(x: f32, scale: f32, zero_point: i32) -> i8 {
    // Bounded first so the integer conversion below is exact; NaN stays NaN and converts to 0.
    let y = (x / scale).clamp(-512.0, 512.0);
    let truncated = y as i32; // toward zero, exact for |y| ≤ 512
    let fraction = y - truncated as f32; // exact: both are small multiples of y's ulp
    let rounded = if fraction >= 0.5 {
        truncated + 1
    } else if fraction <= -0.5 {
        truncated - 1
    } else {
        truncated
    };
    (rounded.saturating_add(zero_point)).clamp(-128, 127) as i8
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rescale_rounds_half_away_from_zero() {
        // 7·3/4 = 5.25 → 5; with m = 1, n = 2: 22/4 = 5.5 → 6 and −22/4 → −6 (ties away).
        assert_eq!(rescale(7, 3, 2), 5);
        assert_eq!(rescale(-7, 3, 2), -5);
        assert_eq!(rescale(22, 1, 2), 6);
        assert_eq!(rescale(-22, 1, 2), -6);
        assert_eq!(rescale(21, 1, 2), 5); // 5.25
        assert_eq!(rescale(23, 1, 2), 6); // 5.75
                                          // m = 2^30, n = 31 is the multiplier 0.5: 5 · 0.5 = 2.5 → 3, 1 · 0.5 → 1, −1 · 0.5 → −1.
        assert_eq!(rescale(5, 1 << 30, 31), 3);
        assert_eq!(rescale(1, 1 << 30, 31), 1);
        assert_eq!(rescale(-1, 1 << 30, 31), -1);
        assert_eq!(rescale(0, 1 << 30, 31), 0);
        // n = 0 is a plain product.
        assert_eq!(rescale(-4, 3, 0), -12);
        // The largest magnitudes do not overflow: (2^31 − 1)^2 / 2^62 ≈ 0.99999999953 → 1.
        assert_eq!(rescale(i32::MAX, i32::MAX, 62), 1);
        assert_eq!(rescale(i32::MIN, i32::MAX, 62), -1);
    }

    #[test]
    fn requantize_clamps_to_relu_and_int8() {
        // 1000 · 0.5 = 500 → saturates at 127; −1000 · 0.5 − 128 → clamps at the zero point.
        assert_eq!(requantize_relu(1000, 1 << 30, 31, -128), 127);
        assert_eq!(requantize_relu(-1000, 1 << 30, 31, -128), -128);
        // 9 · 0.5 = 4.5 → 5, plus zero point −128 → −123.
        assert_eq!(requantize_relu(9, 1 << 30, 31, -128), -123);
        // A negative real value is clamped to the zero point (ReLU), here 10.
        assert_eq!(requantize_relu(-9, 1 << 30, 31, 10), 10);
    }

    #[test]
    fn input_levels_are_exact() {
        let scale = 1.0 / 252.0;
        let expected = [(0.0, -126), (0.25, -63), (0.5, 0), (0.75, 63), (1.0, 126)];
        for (x, q) in expected {
            assert_eq!(quantize_input(x, scale, -126), q, "x = {x}");
        }
        assert_eq!(quantize_input(2.0, scale, -126), 127);
        assert_eq!(quantize_input(-1.0, scale, -126), -128);
        assert_eq!(quantize_input(f32::NAN, scale, -126), -126);
        // Ties: 0.375 / 0.25 = 1.5 → 2 and −1.5 → −2; 0.3 / 0.25 = 1.2 → 1.
        assert_eq!(quantize_input(0.375, 0.25, 0), 2);
        assert_eq!(quantize_input(-0.375, 0.25, 0), -2);
        assert_eq!(quantize_input(0.3, 0.25, 0), 1);
    }
}
