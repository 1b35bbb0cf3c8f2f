//! The virtual material testbed recovers the paper's table (`docs/paper.md` §6) within 10 %, and
//! the paper's criteria select polyurethane 90A.

use vlca_sim::elastomer::Material;
use vlca_sim::testbed::{characterise, select_material};

fn within(measured: f64, table: f64, rel: f64, abs_floor: f64) -> bool {
    (measured - table).abs() <= (rel * table.abs()).max(abs_floor)
}

#[test]
fn testbed_recovers_the_material_table() {
    for seed in [11, 12, 13] {
        check_seed(seed);
    }
}

fn check_seed(seed: u64) {
    let mut reports = Vec::new();
    for m in Material::ALL {
        let r = characterise(m, seed);
        let d = m.data();
        println!(
            "{:26} R2 {:.4} ({:.3})  creep {:5.2} % ({:?})  set {:5.2} % ({:?})  k {:9.0} N/mm ({:.1})  b {:7.0} ({:.0})  m {:.2} kg  hyst {:.3} J",
            d.name, r.linearity_r2, d.linearity_r2, r.creep_pct, d.creep_pct, r.compression_set_pct,
            d.compression_set_pct, r.stiffness_n_per_m / 1000.0, d.stiffness_n_per_m / 1000.0,
            r.damping_ns_per_m, d.damping_ns_per_m, r.fitted_mass_kg, r.hysteresis_j
        );
        assert!(
            within(r.linearity_r2, d.linearity_r2, 0.10, 0.0),
            "{m:?} R2"
        );
        // The stricter check: the non-linearity 1 - R² itself within 50 %.
        assert!(
            within(1.0 - r.linearity_r2, 1.0 - d.linearity_r2, 0.5, 0.0),
            "{m:?} 1-R2 {} vs {}",
            1.0 - r.linearity_r2,
            1.0 - d.linearity_r2
        );
        if let Some(c) = d.creep_pct {
            assert!(within(r.creep_pct, c, 0.10, 1.0), "{m:?} creep");
        }
        if let Some(s) = d.compression_set_pct {
            assert!(within(r.compression_set_pct, s, 0.10, 0.1), "{m:?} set");
        }
        assert!(
            within(r.stiffness_n_per_m, d.stiffness_n_per_m, 0.10, 0.0),
            "{m:?} k"
        );
        assert!(
            within(r.damping_ns_per_m, d.damping_ns_per_m, 0.10, 500.0),
            "{m:?} b"
        );
        reports.push(r);
    }
    assert_eq!(select_material(&reports), Some(Material::Polyurethane90A));
}
