//! The paper's virtual material testbed (`docs/paper.md` §6): four experiments run on a sample
//! model of any material, each measuring what the paper's table reports.
//!
//! 1. **Linearity** — the displacement ramps from 0 to the 0.5 mm span in 2 s and back; the
//!    force of the loading branch is fitted with a line, giving R²; the loop area is the
//!    hysteresis energy.
//! 2. **Stress relaxation** — a 50 ms ramp to 0.1 mm, then held 300 s; creep is the force
//!    lost from the end of the ramp (motion stopped) to 300 s, each reading a 20-sample mean.
//! 3. **Compression set** — compressed to the span for 22 h (ASTM D395 method B), released for
//!    30 min; the set is the free length lost (where the force is zero) as a fraction of the
//!    applied deflection.
//! 4. **Frequency response** — the sample sits between ground and the testbed's moving mass
//!    (10 kg) with the testbed drivetrain damping 8000 N·s/m (`docs/paper.md` §6); an exponential
//!    force chirp from 0.5 to 200 Hz drives the mass; `1/H(jω) = k - m ω² + j c ω` is fitted by
//!    least squares from 5 to 200 Hz and the drivetrain's 8000 N·s/m subtracted from `c`.
//!
//! Sensors: force ±0.5 N and displacement ±0.05 µm Gaussian noise from a seeded stream.

use crate::elastomer::{Elastomer, ElastomerParams, Material, SAMPLE_SPAN_M};
use crate::rng::SimRng;

/// Testbed drivetrain damping, N·s/m (`docs/paper.md` §6).
pub const TESTBED_DAMPING_NS_PER_M: f64 = 8000.0;
/// Testbed moving mass, kg (chosen).
pub const TESTBED_MASS_KG: f64 = 10.0;

/// What the testbed measured on one material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TestbedReport {
    /// Material.
    pub material: Material,
    /// Linearity R² of the loading branch.
    pub linearity_r2: f64,
    /// Hysteresis loop energy of the linearity cycle, J.
    pub hysteresis_j: f64,
    /// Stress relaxation after 300 s, %.
    pub creep_pct: f64,
    /// Compression set, % of the applied deflection.
    pub compression_set_pct: f64,
    /// Stiffness from the frequency-response fit, N/m.
    pub stiffness_n_per_m: f64,
    /// Damping from the fit, drivetrain subtracted, N·s/m.
    pub damping_ns_per_m: f64,
    /// Moving mass from the fit (should be the testbed's 10 kg), kg.
    pub fitted_mass_kg: f64,
}

struct Noise {
    rng: SimRng,
}

impl Noise {
    fn force(&mut self, f: f64) -> f64 {
        f + 0.5 * self.rng.gaussian()
    }
    fn disp(&mut self, x: f64) -> f64 {
        x + 0.05e-6 * self.rng.gaussian()
    }
}

/// R² of the least-squares line through (x, y).
pub fn r_squared(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len().min(y.len()) as f64;
    if n < 3.0 {
        return 0.0;
    }
    let (mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sx += a;
        sy += b;
        sxx += a * a;
        syy += b * b;
        sxy += a * b;
    }
    let cov = sxy - sx * sy / n;
    let vx = sxx - sx * sx / n;
    let vy = syy - sy * sy / n;
    if vx <= 0.0 || vy <= 0.0 {
        return 0.0;
    }
    cov * cov / (vx * vy)
}

/// Experiment 1: returns (R², hysteresis energy J).
pub fn linearity(params: ElastomerParams, seed: u64) -> (f64, f64) {
    let mut e = Elastomer::new(params);
    let mut noise = Noise {
        rng: SimRng::new(seed, 1),
    };
    let dt = 1e-3;
    let t_ramp = 2.0;
    let v = SAMPLE_SPAN_M / t_ramp;
    let n = (t_ramp / dt) as usize;
    let (mut xs, mut fs) = (Vec::with_capacity(n), Vec::with_capacity(n));
    let mut loop_area = 0.0;
    let mut x_prev = 0.0;
    let mut f_prev = 0.0;
    for k in 0..(2 * n) {
        let t = (k + 1) as f64 * dt;
        let (x, vel) = if k < n {
            (v * t, v)
        } else {
            (SAMPLE_SPAN_M - v * (t - t_ramp), -v)
        };
        let f = e.force_n(x, vel);
        e.step(dt, x);
        let (xm, fm) = (noise.disp(x), noise.force(f));
        if k < n {
            xs.push(xm);
            fs.push(fm);
        }
        loop_area += 0.5 * (f + f_prev) * (x - x_prev);
        x_prev = x;
        f_prev = f;
    }
    (r_squared(&xs, &fs), loop_area)
}

/// Experiment 2: stress relaxation after 300 s, %.
pub fn relaxation(params: ElastomerParams, seed: u64) -> f64 {
    let mut e = Elastomer::new(params);
    let mut noise = Noise {
        rng: SimRng::new(seed, 2),
    };
    let x_step = 0.2 * SAMPLE_SPAN_M;
    let t_ramp = 0.05;
    let dt = 1e-3;
    let mut t: f64 = 0.0;
    let mut f0 = 0.0;
    while t < t_ramp - 1e-12 {
        t += dt;
        let x = x_step * (t / t_ramp).min(1.0);
        e.step(dt, x);
        // The first reading once the motion has stopped (no viscous part).
        f0 = e.force_n(x, 0.0);
    }
    // Hold: 1 ms steps for 10 s, then 10 ms steps (the model's updates are exact).
    while t < 300.0 - 1e-9 {
        let h = if t < 10.0 { 1e-3 } else { 1e-2 };
        e.step(h, x_step);
        t += h;
    }
    let f300 = e.force_n(x_step, 0.0);
    // Each reading is the mean of 20 load-cell samples (20 ms at 1 kHz).
    let mut mean = |f: f64| (0..20).map(|_| noise.force(f)).sum::<f64>() / 20.0;
    let (m0, m1) = (mean(f0), mean(f300));
    100.0 * (m0 - m1) / m0
}

/// Experiment 3: compression set, % of the applied deflection.
pub fn compression_set(params: ElastomerParams, seed: u64) -> f64 {
    let mut e = Elastomer::new(params);
    let mut noise = Noise {
        rng: SimRng::new(seed, 3),
    };
    let x_p = SAMPLE_SPAN_M;
    for _ in 0..(22 * 3600) {
        e.step(1.0, x_p);
    }
    // Released: the sample is free (zero force). Let it recover 30 min at its free length,
    // found each second by bisection on F(x) = 0.
    let mut x_free = 0.0;
    for _ in 0..1800 {
        x_free = free_length(&e, x_p);
        e.step(1.0, x_free);
    }
    let measured = noise.disp(free_length(&e, x_p).max(x_free.min(x_p)));
    100.0 * measured / x_p
}

fn free_length(e: &Elastomer, x_max: f64) -> f64 {
    let (mut lo, mut hi) = (-x_max, x_max);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if e.force_n(mid, 0.0) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Experiment 4: (stiffness N/m, damping N·s/m with the drivetrain subtracted, mass kg).
pub fn frequency_response(params: ElastomerParams, seed: u64) -> (f64, f64, f64) {
    let mut e = Elastomer::new(params);
    let mut noise = Noise {
        rng: SimRng::new(seed, 4),
    };
    let (f0, f1, t_chirp, t_tail) = (0.5_f64, 200.0_f64, 20.0_f64, 1.0_f64);
    let dt = 2e-5;
    let decim = 25; // record at 2 kHz
    let amp = params.k0_n_per_m * 1e-5; // about 10 µm at low frequency
    let kk = (f1 / f0).ln();
    let n = ((t_chirp + t_tail) / dt) as usize;
    let (mut x, mut v) = (0.0_f64, 0.0_f64);
    let _ = &mut x;
    let mut rec_f = Vec::with_capacity(n / decim + 1);
    let mut rec_x = Vec::with_capacity(n / decim + 1);
    for k in 0..n {
        let t = k as f64 * dt;
        let u = if t < t_chirp {
            let phase =
                2.0 * std::f64::consts::PI * f0 * t_chirp / kk * ((kk * t / t_chirp).exp() - 1.0);
            amp * phase.sin()
        } else {
            0.0
        };
        if k % decim == 0 {
            rec_f.push(noise.force(u));
            rec_x.push(noise.disp(x));
        }
        let f_s = e.force_n(x, v);
        let a = (u - f_s - TESTBED_DAMPING_NS_PER_M * v) / TESTBED_MASS_KG;
        v += a * dt;
        x += v * dt;
        e.step(dt, x);
    }
    let ts = dt * decim as f64;
    // Weighted least squares on 1/H = k - m ω² + j c ω at log-spaced frequencies, each point
    // weighted by 1/|1/H|² so that relative (not absolute) errors are minimised: otherwise the
    // large m ω² at 200 Hz dominates the intercept k.
    let (mut s1, mut sw2, mut sw4, mut sre, mut srew2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut sim_w, mut sw_sq) = (0.0, 0.0);
    let n_f = 40;
    for i in 0..n_f {
        let f = 5.0 * (200.0_f64 / 5.0).powf(i as f64 / (n_f - 1) as f64);
        let w = 2.0 * std::f64::consts::PI * f;
        let (mut fr, mut fi, mut xr, mut xi) = (0.0, 0.0, 0.0, 0.0);
        for (k, (uf, ux)) in rec_f.iter().zip(&rec_x).enumerate() {
            let (s, c) = (w * k as f64 * ts).sin_cos();
            fr += uf * c;
            fi -= uf * s;
            xr += ux * c;
            xi -= ux * s;
        }
        // 1/H = F/X.
        let den = xr * xr + xi * xi;
        let re = (fr * xr + fi * xi) / den;
        let im = (fi * xr - fr * xi) / den;
        let wt = 1.0 / (re * re + im * im);
        let w2 = w * w;
        s1 += wt;
        sw2 += wt * w2;
        sw4 += wt * w2 * w2;
        sre += wt * re;
        srew2 += wt * re * w2;
        sim_w += wt * im * w;
        sw_sq += wt * w2;
    }
    // re = k - m w²: weighted normal equations.
    let det = s1 * sw4 - sw2 * sw2;
    let k = (sre * sw4 - srew2 * sw2) / det;
    let m = -(s1 * srew2 - sw2 * sre) / det;
    let c = sim_w / sw_sq;
    (k, c - TESTBED_DAMPING_NS_PER_M, m)
}

/// Runs the four experiments on a material's sample model.
pub fn characterise(material: Material, seed: u64) -> TestbedReport {
    let p = ElastomerParams::sample(material);
    let (r2, hyst) = linearity(p, seed);
    let (k, b, m) = frequency_response(p, seed);
    TestbedReport {
        material,
        linearity_r2: r2,
        hysteresis_j: hyst,
        creep_pct: relaxation(p, seed),
        compression_set_pct: compression_set(p, seed),
        stiffness_n_per_m: k,
        damping_ns_per_m: b,
        fitted_mass_kg: m,
    }
}

/// The paper's selection (`docs/paper.md` §6, Section "viscoelastic material characterization"):
/// high linearity (R² ≥ 0.99), low compression set (≤ 3 %), low creep (≤ 20 %) and real damping
/// (≥ 10 000 N·s/m), then the cheapest. Returns `None` when nothing qualifies.
pub fn select_material(reports: &[TestbedReport]) -> Option<Material> {
    reports
        .iter()
        .filter(|r| {
            r.linearity_r2 >= 0.99
                && r.compression_set_pct <= 3.0
                && r.creep_pct <= 20.0
                && r.damping_ns_per_m >= 10_000.0
        })
        .min_by(|a, b| {
            let ca = a.material.data().cost_usd.unwrap_or(f64::INFINITY);
            let cb = b.material.data().cost_usd.unwrap_or(f64::INFINITY);
            ca.total_cmp(&cb)
        })
        .map(|r| r.material)
}
