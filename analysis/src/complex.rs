//! Complex numbers on `f64`: `num-complex`'s [`Complex64`], with the few constructors and
//! conversions that transfer functions at `s = jω` need ([`ComplexExt`]).

pub use num_complex::Complex64 as Complex;

/// What evaluating transfer functions adds to [`Complex`].
pub trait ComplexExt: Sized {
    /// A real number.
    fn real(re: f64) -> Self;
    /// `j·ω`, the Laplace variable on the imaginary axis.
    fn jw(omega_rad_s: f64) -> Self;
    /// Magnitude in decibels, `20 log10 |z|`.
    fn db(self) -> f64;
}

impl ComplexExt for Complex {
    fn real(re: f64) -> Self {
        Complex::new(re, 0.0)
    }

    fn jw(omega_rad_s: f64) -> Self {
        Complex::new(0.0, omega_rad_s)
    }

    fn db(self) -> f64 {
        20.0 * self.norm().log10()
    }
}

/// `raw` (degrees) shifted by a multiple of 360 to lie within 180 of `reference`: phase
/// unwrapping along a frequency grid.
pub fn unwrap_near(raw: f64, reference: f64) -> f64 {
    raw - 360.0 * ((raw - reference) / 360.0).round()
}

/// Serializes a [`Complex`] as `{"re": .., "im": ..}` (num-complex's own serde form is a pair).
#[cfg(feature = "serde")]
pub fn serialize_re_im<S: serde::Serializer>(z: &Complex, s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeStruct;
    let mut st = s.serialize_struct("Complex", 2)?;
    st.serialize_field("re", &z.re)?;
    st.serialize_field("im", &z.im)?;
    st.end()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_inverts_multiplication() {
        let a = Complex::new(1.5, -2.0);
        let b = Complex::new(-0.3, 0.7);
        let c = a * b / b;
        assert!((c - a).norm() < 1e-12);
    }

    #[test]
    fn polar_round_trip() {
        let z = Complex::from_polar(2.0, 0.75);
        assert!((z.norm() - 2.0).abs() < 1e-12);
        assert!((z.arg() - 0.75).abs() < 1e-12);
        assert!((Complex::jw(core::f64::consts::PI).exp() + 1.0).norm() < 1e-12);
        assert!((Complex::real(10.0).db() - 20.0).abs() < 1e-12);
    }
}
