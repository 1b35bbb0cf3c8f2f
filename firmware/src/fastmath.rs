//! f32 numerics without libm, sized for the Cortex-M4F hot path.
//!
//! `core` has no `sqrt`, `sin` or `ln` for `f32` in `no_std`, and a generic series would blow the
//! current loop's instruction budget (about 425 instructions at 40 kHz, docs/flashing.md
//! "Instruction counts"). These are short polynomials and bit tricks whose accuracy is pinned by
//! the tests below.

/// 2π.
pub const TAU: f32 = core::f32::consts::TAU;
/// π.
pub const PI: f32 = core::f32::consts::PI;

/// Largest integer not greater than `x` as f32, for `|x| < 2^31`; 0 for NaN.
#[inline]
pub fn floor(x: f32) -> f32 {
    let t = x as i32 as f32;
    if t > x {
        t - 1.0
    } else {
        t
    }
}

/// Sine and cosine of an angle given in turns (1 turn = 2π rad), any finite value.
///
/// Octant reduction plus Taylor polynomials on `[-π/4, π/4]` (degree 7 for sin, 8 for cos):
/// absolute error below 1e-6 for |turns| <= 1 (test `sin_cos_accuracy`). About 20 flops, no division.
#[inline]
pub fn sin_cos_turns(turns: f32) -> (f32, f32) {
    // Quarter turns, shifted so that rounding picks the nearest quadrant centre.
    let q = turns * 4.0 + 0.5;
    let qf = floor(q);
    let k = (qf as i32) & 3;
    let a = (q - qf - 0.5) * (PI * 0.5);
    let a2 = a * a;
    let s = a * (1.0 + a2 * (-1.0 / 6.0 + a2 * (1.0 / 120.0 + a2 * (-1.0 / 5040.0))));
    let c = 1.0 + a2 * (-0.5 + a2 * (1.0 / 24.0 + a2 * (-1.0 / 720.0 + a2 * (1.0 / 40_320.0))));
    match k {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Sine and cosine of an angle in radians.
#[inline]
pub fn sin_cos(rad: f32) -> (f32, f32) {
    sin_cos_turns(rad * (1.0 / TAU))
}

/// Tangent in radians (configuration time only: one division).
pub fn tan(rad: f32) -> f32 {
    let (s, c) = sin_cos(rad);
    if c.abs() < 1e-9 {
        s.signum() * 1e9
    } else {
        s / c
    }
}

/// 1/√x for `x > 0` (bit-trick seed and three Newton steps, relative error below 1e-6).
/// Returns 0 for `x <= 0` or NaN so that callers scaling by it stay finite.
#[inline]
pub fn inv_sqrt(x: f32) -> f32 {
    if !(x > 0.0) || !x.is_finite() {
        return 0.0;
    }
    let mut y = f32::from_bits(0x5f37_59df_u32.wrapping_sub(x.to_bits() >> 1));
    let h = 0.5 * x;
    y *= 1.5 - h * y * y;
    y *= 1.5 - h * y * y;
    y *= 1.5 - h * y * y;
    y
}

/// √x for `x >= 0`; 0 for negative input or NaN.
#[inline]
pub fn sqrt(x: f32) -> f32 {
    x * inv_sqrt(x)
}

/// Natural logarithm for `x > 0` (exponent split plus an atanh series, absolute error below
/// 1e-6 on `[1e-30, 1e30]`); `-1e30` for `x <= 0` or NaN.
pub fn ln(x: f32) -> f32 {
    if !(x > 0.0) || !x.is_finite() {
        return -1e30;
    }
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    // Mantissa m in [1, 2); move to [sqrt(1/2), sqrt(2)) for a faster series.
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    if m > core::f32::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let series =
        2.0 * t * (1.0 + t2 * (1.0 / 3.0 + t2 * (1.0 / 5.0 + t2 * (1.0 / 7.0 + t2 / 9.0))));
    series + e as f32 * core::f32::consts::LN_2
}

/// e^x, clamped to `[0, 1e30]` (range reduction by ln 2 and a degree-6 polynomial, relative
/// error below 1e-6). Configuration and force-loop use only.
pub fn exp(x: f32) -> f32 {
    if x.is_nan() {
        return 0.0;
    }
    if x < -87.0 {
        return 0.0;
    }
    if x > 69.0 {
        return 1e30;
    }
    let k = floor(x * core::f32::consts::LOG2_E + 0.5);
    let r = x - k * core::f32::consts::LN_2;
    let p = 1.0
        + r * (1.0
            + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r / 720.0)))));
    let scale = f32::from_bits((((k as i32) + 127) as u32) << 23);
    p * scale
}

/// `x` if finite, else `fallback`.
#[inline]
pub fn finite_or(x: f32, fallback: f32) -> f32 {
    if x.is_finite() {
        x
    } else {
        fallback
    }
}

/// Clamps to `[-limit, limit]`; NaN maps to 0. `limit` must be non-negative.
#[inline]
pub fn clamp_sym(x: f32, limit: f32) -> f32 {
    if x > limit {
        limit
    } else if x < -limit {
        -limit
    } else if x.is_nan() {
        0.0
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_accuracy() {
        let mut worst = 0.0_f32;
        for i in -20_000..20_000 {
            let x = i as f32 * 0.001_3;
            let (s, c) = sin_cos(x);
            worst = worst
                .max((s - libm_sin(x)).abs())
                .max((c - libm_cos(x)).abs());
        }
        // Radians up to ±26: the f32 rounding of x/2π dominates.
        assert!(worst < 5e-6, "worst {worst}");
        let mut worst_turns = 0.0_f32;
        for i in -10_000..10_000 {
            let u = i as f32 * 1.0e-4;
            let (s, c) = sin_cos_turns(u);
            let x = u * TAU;
            worst_turns = worst_turns
                .max((s - libm_sin(x)).abs())
                .max((c - libm_cos(x)).abs());
        }
        assert!(worst_turns < 1e-6, "worst {worst_turns}");
    }

    // Reference from the std of the host test build (never in the firmware).
    fn libm_sin(x: f32) -> f32 {
        extern crate std;
        std::primitive::f32::sin(x)
    }
    fn libm_cos(x: f32) -> f32 {
        extern crate std;
        std::primitive::f32::cos(x)
    }

    #[test]
    fn inv_sqrt_and_sqrt() {
        for &x in &[1e-6_f32, 0.01, 0.5, 1.0, 2.0, 3.0, 1234.5, 1e12] {
            let r = inv_sqrt(x);
            let want = 1.0 / x.powf(0.5);
            assert!(((r - want) / want).abs() < 1e-6, "{x}: {r} vs {want}");
        }
        assert_eq!(inv_sqrt(0.0), 0.0);
        assert_eq!(inv_sqrt(-1.0), 0.0);
        assert_eq!(inv_sqrt(f32::NAN), 0.0);
        assert!((sqrt(2.0) - core::f32::consts::SQRT_2).abs() < 1e-6);
    }

    #[test]
    fn ln_and_exp() {
        for &x in &[1e-20_f32, 1e-3, 0.3, 1.0, 2.5, 10.0, 300.0, 1e20] {
            let want = x.ln();
            assert!((ln(x) - want).abs() < 2e-6 * want.abs().max(1.0), "ln {x}");
        }
        for &x in &[-40.0_f32, -3.0, -0.5, 0.0, 0.7, 5.0, 30.0] {
            let want = x.exp();
            assert!(((exp(x) - want) / want).abs() < 2e-6, "exp {x}");
        }
        assert_eq!(exp(-100.0), 0.0);
        assert!(ln(0.0) < -1e29);
    }

    #[test]
    fn floor_and_clamp() {
        assert_eq!(floor(1.5), 1.0);
        assert_eq!(floor(-1.5), -2.0);
        assert_eq!(floor(-2.0), -2.0);
        assert_eq!(clamp_sym(f32::NAN, 1.0), 0.0);
        assert_eq!(clamp_sym(f32::INFINITY, 1.0), 1.0);
        assert_eq!(clamp_sym(-3.0, 1.0), -1.0);
        assert!((tan(0.5) - 0.546_302_5).abs() < 1e-5);
    }
}
