//! Stress-relaxation (creep) model: one-term Prony series / standard linear solid.
//!
//! `F = k_∞ x + k_1 (x − z)`, `τ ż = x − z`, with instantaneous stiffness `k_r = k_∞ + k_1`
//! (what the dynamic identification sees, `docs/paper.md` §1). Written as `F = k_r (x − g z)`,
//! `g = k_1/k_r`. Under a deflection held from t = 0 the force relaxes to `k_r x (1 − g)` and
//! the paper's 300 s creep figure is `g (1 − e^{−300/τ})` (`docs/paper.md` §6).

/// The creep state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CreepModel {
    g: f32,
    alpha: f32,
    z: f32,
    primed: bool,
}

impl CreepModel {
    /// Relaxed fraction `g`, time constant `tau_s`, sample period `dt_s`.
    pub fn new(g: f32, tau_s: f32, dt_s: f32) -> Self {
        Self {
            g,
            alpha: 1.0 - crate::fastmath::exp(-dt_s / tau_s),
            z: 0.0,
            primed: false,
        }
    }

    /// The effective deflection `x − g z` for a new deflection `x` (the first sample is taken as
    /// relaxed equilibrium: z = x).
    #[inline]
    pub fn step(&mut self, x_m: f32) -> f32 {
        if self.primed {
            self.z += self.alpha * (x_m - self.z);
        } else {
            self.z = x_m;
            self.primed = true;
        }
        x_m - self.g * self.z
    }

    /// Relaxation fraction predicted after holding for `t_s` seconds.
    pub fn relaxation_after(g: f32, tau_s: f32, t_s: f32) -> f32 {
        g * (1.0 - crate::fastmath::exp(-t_s / tau_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_polyurethane_model_gives_the_papers_300_s_creep() {
        let c = crate::config::Creep::PU90A;
        let r = CreepModel::relaxation_after(c.fraction, c.tau_s, 300.0);
        assert!((r - 0.153).abs() < 0.002, "{r}");
    }

    #[test]
    fn held_step_relaxes_exponentially() {
        let dt = 1e-3;
        let mut m = CreepModel::new(0.2, 10.0, dt);
        m.step(0.0);
        let mut eff = 0.0;
        for _ in 0..10_000 {
            eff = m.step(1.0);
        }
        // After one τ: 1 − g (1 − e^-1).
        let want = 1.0 - 0.2 * (1.0 - (-1.0_f32).exp());
        assert!((eff - want).abs() < 1e-3, "{eff} vs {want}");
    }
}
