//! Small numerical helpers for the experiments: least squares, sine fits on irregular samples,
//! RMS and peak, step-response fits.

use crate::complex::Complex;
use core::f64::consts::PI;
use vlca_analysis::search::golden_section_min;

/// Solves `a x = b` for square `a` (Gaussian elimination, partial pivoting); `None` if singular.
pub fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let n = b.len();
    if a.len() != n || a.iter().any(|r| r.len() != n) {
        return None;
    }
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-300 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        let pivot_row = a[c].clone();
        let pivot_b = b[c];
        for (row, br) in a.iter_mut().zip(b.iter_mut()).skip(c + 1) {
            let f = row[c] / pivot_row[c];
            for (x, p) in row.iter_mut().zip(pivot_row.iter()).skip(c) {
                *x -= f * p;
            }
            *br -= f * pivot_b;
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let mut acc = b[r];
        for k in (r + 1)..n {
            acc -= a[r][k] * x[k];
        }
        x[r] = acc / a[r][r];
    }
    Some(x)
}

/// Least squares `min |A x - y|` through the normal equations (columns scaled to unit norm first
/// for conditioning). Every row of `rows` must have the same length.
pub fn lstsq(rows: &[Vec<f64>], y: &[f64]) -> Option<Vec<f64>> {
    let n = rows.first()?.len();
    let scale: Vec<f64> = (0..n)
        .map(|j| {
            let s = rows.iter().map(|r| r[j] * r[j]).sum::<f64>().sqrt();
            if s > 0.0 {
                s
            } else {
                1.0
            }
        })
        .collect();
    let mut ata = vec![vec![0.0; n]; n];
    let mut aty = vec![0.0; n];
    for (r, &yv) in rows.iter().zip(y) {
        for i in 0..n {
            let ri = r[i] / scale[i];
            aty[i] += ri * yv;
            for j in 0..n {
                ata[i][j] += ri * r[j] / scale[j];
            }
        }
    }
    let x = solve(ata, aty)?;
    Some(x.iter().zip(&scale).map(|(v, s)| v / s).collect())
}

/// Fits `y ≈ c + Re(A e^{jωt})` at frequency `hz` to samples at arbitrary times; returns the
/// complex amplitude `A` (so `|A|` is the sine amplitude and `arg A` its phase) and `c`.
pub fn sine_fit(t_s: &[f64], y: &[f64], hz: f64) -> Option<(Complex, f64)> {
    let w = 2.0 * PI * hz;
    let rows: Vec<Vec<f64>> = t_s
        .iter()
        .map(|&t| vec![1.0, (w * t).cos(), (w * t).sin()])
        .collect();
    let x = lstsq(&rows, y)?;
    // c + a cos + b sin = c + Re((a - j b) e^{jωt}).
    Some((Complex::new(x[1], -x[2]), x[0]))
}

/// Root mean square.
pub fn rms(x: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

/// Largest absolute value.
pub fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |a, v| a.max(v.abs()))
}

/// Mean.
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        return 0.0;
    }
    x.iter().sum::<f64>() / x.len() as f64
}

/// Fits a first-order step response `y(t) = y0 + g (1 - e^{-(t - t0)/τ})` (for `t ≥ t0`):
/// `τ` by golden-section search in `[tau_min, tau_max]`, `y0` and `g` by linear least squares.
/// Returns `(g, τ, y0)`.
pub fn fit_first_order_step(
    t_s: &[f64],
    y: &[f64],
    t0_s: f64,
    tau_min: f64,
    tau_max: f64,
) -> Option<(f64, f64, f64)> {
    let fit = |tau: f64| -> Option<(f64, f64, f64)> {
        let rows: Vec<Vec<f64>> = t_s
            .iter()
            .map(|&t| vec![1.0, 1.0 - (-(t - t0_s).max(0.0) / tau).exp()])
            .collect();
        let x = lstsq(&rows, y)?;
        let cost = rows
            .iter()
            .zip(y)
            .map(|(r, yv)| (x[0] * r[0] + x[1] * r[1] - yv).powi(2))
            .sum::<f64>();
        Some((x[1], x[0], cost))
    };
    let cost = |l: f64| fit(l.exp()).map_or(f64::INFINITY, |f| f.2);
    let tau = golden_section_min(cost, tau_min.ln(), tau_max.ln(), 80).exp();
    let (gain, y0, _) = fit(tau)?;
    Some((gain, tau, y0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lstsq_recovers_a_line() {
        let rows: Vec<Vec<f64>> = (0..10).map(|k| vec![1.0, k as f64]).collect();
        let y: Vec<f64> = (0..10).map(|k| 2.0 + 0.5 * k as f64).collect();
        let x = lstsq(&rows, &y).unwrap_or_default();
        assert!((x[0] - 2.0).abs() < 1e-9 && (x[1] - 0.5).abs() < 1e-9);
    }

    #[test]
    fn sine_fit_on_irregular_samples() {
        let t: Vec<f64> = (0..200)
            .map(|k| 0.011 * k as f64 + 0.001 * (k % 3) as f64)
            .collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&t| 3.0 + 2.0 * (2.0 * PI * 4.0 * t + 0.5).cos())
            .collect();
        let (a, c) = sine_fit(&t, &y, 4.0).unwrap_or_default();
        assert!(
            (a.norm() - 2.0).abs() < 1e-9 && (a.arg() - 0.5).abs() < 1e-9 && (c - 3.0).abs() < 1e-9
        );
    }

    #[test]
    fn first_order_step_fit() {
        let t: Vec<f64> = (0..300).map(|k| 0.01 * k as f64).collect();
        let y: Vec<f64> = t
            .iter()
            .map(|&t| 1.0 + 5.0 * (1.0 - (-(t - 0.5f64).max(0.0) / 0.2).exp()))
            .collect();
        let (g, tau, y0) = fit_first_order_step(&t, &y, 0.5, 0.01, 10.0).unwrap_or_default();
        assert!((g - 5.0).abs() < 1e-6 && (tau - 0.2).abs() < 1e-6 && (y0 - 1.0).abs() < 1e-6);
    }
}
