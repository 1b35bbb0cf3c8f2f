//! Prints the virtual material testbed's results next to the paper's table (`docs/paper.md` §6)
//! as Markdown, and the material the paper's criteria select.
//!
//! `cargo run -p vlca-sim --example material_table`

use vlca_sim::elastomer::Material;
use vlca_sim::testbed::{characterise, select_material};

fn opt(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |x| format!("{x}"))
}

fn main() {
    println!("| material | R² sim (paper) | creep % sim (paper) | set % sim (paper) | k N/mm sim (paper) | b N·s/m sim (paper) | hysteresis J |");
    println!("|---|---|---|---|---|---|---|");
    let mut reports = Vec::new();
    for m in Material::ALL {
        let r = characterise(m, 11);
        let d = m.data();
        println!(
            "| {} | {:.4} ({}) | {:.2} ({}) | {:.2} ({}) | {:.0} ({}) | {:.0} ({}) | {:.3} |",
            d.name,
            r.linearity_r2,
            d.linearity_r2,
            r.creep_pct,
            opt(d.creep_pct),
            r.compression_set_pct,
            opt(d.compression_set_pct),
            r.stiffness_n_per_m / 1000.0,
            d.stiffness_n_per_m / 1000.0,
            r.damping_ns_per_m,
            d.damping_ns_per_m,
            r.hysteresis_j
        );
        reports.push(r);
    }
    match select_material(&reports) {
        Some(m) => println!("\nselected by the paper's criteria: {}", m.data().name),
        None => println!("\nno material meets the paper's criteria"),
    }
}
