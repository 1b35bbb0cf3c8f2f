//! A minimal complex number on `f64`, enough for evaluating transfer functions at `s = jω`.

use core::ops::{Add, Div, Mul, Neg, Sub};

/// A complex number `re + j·im`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Complex {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

impl Complex {
    /// `re + j·im`.
    pub const fn new(re: f64, im: f64) -> Self {
        Self { re, im }
    }

    /// A real number.
    pub const fn real(re: f64) -> Self {
        Self { re, im: 0.0 }
    }

    /// `j·ω`, the Laplace variable on the imaginary axis.
    pub const fn jw(omega_rad_s: f64) -> Self {
        Self {
            re: 0.0,
            im: omega_rad_s,
        }
    }

    /// `e^{jθ}`.
    pub fn from_polar(mag: f64, phase_rad: f64) -> Self {
        Self {
            re: mag * phase_rad.cos(),
            im: mag * phase_rad.sin(),
        }
    }

    /// Magnitude `|z|`.
    pub fn abs(self) -> f64 {
        self.re.hypot(self.im)
    }

    /// Argument in `(-π, π]`.
    pub fn arg(self) -> f64 {
        self.im.atan2(self.re)
    }

    /// Magnitude in decibels, `20 log10 |z|`.
    pub fn db(self) -> f64 {
        20.0 * self.abs().log10()
    }

    /// Complex conjugate.
    pub fn conj(self) -> Self {
        Self {
            re: self.re,
            im: -self.im,
        }
    }

    /// `e^{z}`.
    pub fn exp(self) -> Self {
        Self::from_polar(self.re.exp(), self.im)
    }

    /// `1 / z`.
    pub fn recip(self) -> Self {
        Self::real(1.0) / self
    }

    /// Squared magnitude.
    pub fn norm_sqr(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
}

impl Add for Complex {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::new(self.re + o.re, self.im + o.im)
    }
}

impl Sub for Complex {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::new(self.re - o.re, self.im - o.im)
    }
}

impl Mul for Complex {
    type Output = Self;
    fn mul(self, o: Self) -> Self {
        Self::new(
            self.re * o.re - self.im * o.im,
            self.re * o.im + self.im * o.re,
        )
    }
}

impl Div for Complex {
    type Output = Self;
    fn div(self, o: Self) -> Self {
        let d = o.norm_sqr();
        Self::new(
            (self.re * o.re + self.im * o.im) / d,
            (self.im * o.re - self.re * o.im) / d,
        )
    }
}

impl Neg for Complex {
    type Output = Self;
    fn neg(self) -> Self {
        Self::new(-self.re, -self.im)
    }
}

impl Add<f64> for Complex {
    type Output = Self;
    fn add(self, o: f64) -> Self {
        Self::new(self.re + o, self.im)
    }
}

impl Sub<f64> for Complex {
    type Output = Self;
    fn sub(self, o: f64) -> Self {
        Self::new(self.re - o, self.im)
    }
}

impl Mul<f64> for Complex {
    type Output = Self;
    fn mul(self, o: f64) -> Self {
        Self::new(self.re * o, self.im * o)
    }
}

impl Div<f64> for Complex {
    type Output = Self;
    fn div(self, o: f64) -> Self {
        Self::new(self.re / o, self.im / o)
    }
}

impl Add<Complex> for f64 {
    type Output = Complex;
    fn add(self, o: Complex) -> Complex {
        o + self
    }
}

impl Sub<Complex> for f64 {
    type Output = Complex;
    fn sub(self, o: Complex) -> Complex {
        Complex::new(self - o.re, -o.im)
    }
}

impl Mul<Complex> for f64 {
    type Output = Complex;
    fn mul(self, o: Complex) -> Complex {
        o * self
    }
}

impl Div<Complex> for f64 {
    type Output = Complex;
    fn div(self, o: Complex) -> Complex {
        Complex::real(self) / o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_inverts_multiplication() {
        let a = Complex::new(1.5, -2.0);
        let b = Complex::new(-0.3, 0.7);
        let c = a * b / b;
        assert!((c - a).abs() < 1e-12);
    }

    #[test]
    fn polar_round_trip() {
        let z = Complex::from_polar(2.0, 0.75);
        assert!((z.abs() - 2.0).abs() < 1e-12);
        assert!((z.arg() - 0.75).abs() < 1e-12);
        assert!((Complex::jw(core::f64::consts::PI).exp() + 1.0).abs() < 1e-12);
    }
}
