//! Scalar minimisation.

/// The minimiser of a unimodal `f` on `[lo, hi]` by golden-section search: `iterations`
/// steps, each shrinking the bracket by 0.618 and costing one evaluation; returns the middle
/// of the last bracket.
pub fn golden_section_min(f: impl Fn(f64) -> f64, lo: f64, hi: f64, iterations: usize) -> f64 {
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut lo, mut hi) = (lo, hi);
    let mut x1 = hi - g * (hi - lo);
    let mut x2 = lo + g * (hi - lo);
    let (mut c1, mut c2) = (f(x1), f(x2));
    for _ in 0..iterations {
        if c1 < c2 {
            hi = x2;
            x2 = x1;
            c2 = c1;
            x1 = hi - g * (hi - lo);
            c1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            c1 = c2;
            x2 = lo + g * (hi - lo);
            c2 = f(x2);
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_minimum_of_a_parabola() {
        // A smooth minimum is flat: f64 resolves it to about sqrt(ε) ≈ 1e-8.
        let x = golden_section_min(|x| (x - 0.3).powi(2) + 1.0, -2.0, 5.0, 60);
        assert!((x - 0.3).abs() < 1e-6, "{x}");
        let x = golden_section_min(|x| (x - 0.3).abs(), -2.0, 5.0, 60);
        assert!((x - 0.3).abs() < 1e-9, "{x}");
        // Off-centre bracket, minimum at its edge.
        let x = golden_section_min(|x| x, 1.0, 2.0, 60);
        assert!((x - 1.0).abs() < 1e-9, "{x}");
    }
}
