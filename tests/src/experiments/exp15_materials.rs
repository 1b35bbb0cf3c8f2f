//! Experiment 15: the paper's material table from the simulator's virtual material testbed
//! (`vlca_sim::testbed`: force vs displacement, 300 s stress relaxation, compression set, chirp
//! frequency response with the 8000 N·s/m testbed drivetrain subtracted), and the paper's
//! selection of polyurethane 90A (Section "Selection of Polyurethane 90A").
//!
//! Gates:
//! - every table value the paper gives is recovered: stiffness, damping, creep and compression
//!   set within 10 % (absolute 0.5 percentage points, or 500 N·s/m for damping, where the paper's
//!   value is 0), linearity R² within 0.005 (10 % of R² would not separate the materials, whose
//!   R² span 0.939 to 0.996);
//! - the paper's criteria, applied here to the measured values, select PU 90A: high linearity
//!   (R² ≥ 0.99), low compression set (≤ 3 %), low creep (≤ 20 %), reasonably high damping
//!   (≥ 10 000 N·s/m), then the cheapest; the thresholds are read off the paper's wording and
//!   table. As a threshold-free check, PU 90A also has the best rank sum over the five criteria.

use crate::report::{fmt, ExperimentResult, Row};
use vlca_sim::testbed::{characterise, TestbedReport};
use vlca_sim::Material;

/// Seed of the testbed runs.
pub const SEED: u64 = 15;

fn close(got: f64, paper: f64, rel: f64, abs_if_zero: f64) -> bool {
    if paper == 0.0 {
        got.abs() <= abs_if_zero
    } else {
        ((got - paper) / paper).abs() <= rel
    }
}

/// The paper's criteria on measured values (see the module docs).
pub fn qualifies(r: &TestbedReport) -> bool {
    r.linearity_r2 >= 0.99
        && r.compression_set_pct <= 3.0
        && r.creep_pct <= 20.0
        && r.damping_ns_per_m >= 10_000.0
}

fn cost(m: Material) -> f64 {
    m.data().cost_usd.unwrap_or(f64::INFINITY)
}

/// The selected material: qualifying, then cheapest.
pub fn select(reports: &[TestbedReport]) -> Option<Material> {
    reports
        .iter()
        .filter(|r| qualifies(r))
        .min_by(|a, b| cost(a.material).total_cmp(&cost(b.material)))
        .map(|r| r.material)
}

/// The material with the lowest sum of ranks over R² (high), compression set (low), creep
/// (low), damping (high) and cost (low), among the elastomers (the steel reference excluded).
pub fn rank_sum_winner(reports: &[TestbedReport]) -> Option<Material> {
    let el: Vec<&TestbedReport> = reports
        .iter()
        .filter(|r| r.material != Material::SpringSteel)
        .collect();
    let rank = |key: &dyn Fn(&TestbedReport) -> f64, r: &TestbedReport| -> usize {
        el.iter().filter(|o| key(o) < key(r)).count()
    };
    el.iter()
        .map(|r| {
            let s = rank(&|x| -x.linearity_r2, r)
                + rank(&|x| x.compression_set_pct, r)
                + rank(&|x| x.creep_pct, r)
                + rank(&|x| -x.damping_ns_per_m, r)
                + rank(&|x| cost(x.material), r);
            (s, r.material)
        })
        .min_by_key(|x| x.0)
        .map(|x| x.1)
}

/// Runs experiment 15.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(15, "Materials: virtual testbed and selection");
    let reports: Vec<TestbedReport> = Material::ALL
        .iter()
        .map(|&m| characterise(m, SEED))
        .collect();
    for t in &reports {
        let d = t.material.data();
        let mut ok = close(t.stiffness_n_per_m, d.stiffness_n_per_m, 0.10, 0.0)
            && close(t.damping_ns_per_m, d.damping_ns_per_m, 0.10, 500.0)
            && (t.linearity_r2 - d.linearity_r2).abs() <= 0.005;
        if let Some(c) = d.creep_pct {
            ok &= close(t.creep_pct, c, 0.10, 0.5);
        }
        if let Some(c) = d.compression_set_pct {
            ok &= close(t.compression_set_pct, c, 0.10, 0.5);
        }
        let opt = |x: Option<f64>| x.map_or("-".to_string(), |v| fmt(v, 1));
        r.push(
            Row::gated(
                format!("{}: set % / R² / k N/mm / b N·s/m / creep %", d.name),
                format!(
                    "{} / {} / {} / {} / {}",
                    opt(d.compression_set_pct),
                    fmt(d.linearity_r2, 3),
                    fmt(d.stiffness_n_per_m / 1e3, 0),
                    fmt(d.damping_ns_per_m, 0),
                    opt(d.creep_pct)
                ),
                format!(
                    "{} / {} / {} / {} / {}",
                    fmt(t.compression_set_pct, 1),
                    fmt(t.linearity_r2, 3),
                    fmt(t.stiffness_n_per_m / 1e3, 0),
                    fmt(t.damping_ns_per_m, 0),
                    fmt(t.creep_pct, 1)
                ),
                "10 % (R² ±0.005)",
                ok,
            )
            .calibration(),
        );
    }
    let chosen = select(&reports);
    r.push(Row::gated(
        "paper's criteria on the measured table select",
        "polyurethane 90A",
        chosen.map_or("none".into(), |m| m.data().name.to_string()),
        "PU 90A",
        chosen == Some(Material::Polyurethane90A),
    ));
    let ranked = rank_sum_winner(&reports);
    r.push(Row::gated(
        "best rank sum over the five criteria",
        "polyurethane 90A",
        ranked.map_or("none".into(), |m| m.data().name.to_string()),
        "PU 90A",
        ranked == Some(Material::Polyurethane90A),
    ));
    r
}
