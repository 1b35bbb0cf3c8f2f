//! Runs every experiment (slow ones included) and writes the paper-vs-ours table into
//! `docs/validation.md` between its markers.
//!
//! `cargo run -p vlca-tests --bin validation-report` (add `-- --check` to only verify, or
//! `-- --only 7,8` to run and print some experiments without touching the file).

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use vlca_tests::{experiments, report};

fn main() -> Result<()> {
    let check_only = std::env::args().any(|a| a == "--check");
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../docs/validation.md");
    let doc =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let args: Vec<String> = std::env::args().collect();
    if let Some(list) = args
        .iter()
        .position(|a| a == "--only")
        .and_then(|i| args.get(i + 1))
    {
        let ids: Vec<u8> = list
            .split(',')
            .map(|x| x.trim().parse::<u8>())
            .collect::<Result<_, _>>()
            .context("--only takes experiment numbers, e.g. 7,8")?;
        let mut failed = Vec::new();
        for id in ids {
            let e = experiments::ALL
                .iter()
                .find(|e| e.id == id)
                .with_context(|| format!("no experiment {id}"))?;
            let t = std::time::Instant::now();
            let r = (e.run)();
            r.print();
            println!("  ({:.1} s wall)", t.elapsed().as_secs_f64());
            if !r.passed() {
                failed.push(id);
            }
        }
        if !failed.is_empty() {
            bail!("experiments failing their tolerance: {failed:?}");
        }
        return Ok(());
    }
    let mut results = Vec::new();
    for e in experiments::ALL {
        let t = std::time::Instant::now();
        let r = (e.run)();
        r.print();
        println!("  ({:.1} s wall)", t.elapsed().as_secs_f64());
        results.push(r);
    }
    let ids: Vec<u8> = experiments::ALL.iter().map(|e| e.id).collect();
    if check_only {
        report::check_fresh(&doc, &results, &ids)?;
        println!("docs/validation.md is fresh");
    } else {
        let new = report::splice(&doc, &results)?;
        std::fs::write(&path, new).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if !check_only {
        plots(&path.with_file_name("img"))?;
    }
    let failed: Vec<u8> = results
        .iter()
        .filter(|r| !r.passed())
        .map(|r| r.id)
        .collect();
    if !failed.is_empty() {
        bail!("experiments failing their tolerance: {failed:?}");
    }
    Ok(())
}

/// Bode plots of experiments 1 and 2 into `docs/img/`.
fn plots(dir: &std::path::Path) -> Result<()> {
    use vlca_tests::complex::{Complex, ComplexExt};
    use vlca_tests::experiments::{closed_loop, exp01_open_loop_fr, exp02_closed_loop_fr};
    use vlca_tests::paper_model::{ActuatorParams, Controller};
    use vlca_tests::plot::{bode_png, Curve, Style};
    std::fs::create_dir_all(dir)?;
    let w = |hz: f64| Complex::jw(2.0 * std::f64::consts::PI * hz);
    let id = exp01_open_loop_fr::identify()?;
    let p = ActuatorParams::PAPER;
    let measured: Vec<(f64, Complex)> = id.points.iter().map(|x| (x.hz, x.h)).collect();
    let model: Vec<(f64, Complex)> = vlca_tests::freq::log_grid_hz(0.5, 200.0, 60)
        .into_iter()
        .map(|hz| (hz, p.force_per_current(w(hz))))
        .collect();
    bode_png(
        &dir.join("exp01_open_loop_bode.png"),
        "Experiment 1: blocked output, F_k / i_q [N/A]",
        &[
            Curve {
                name: "measured (chirp, firmware telemetry)".into(),
                style: Style::Measured,
                color: 0,
                points: measured,
            },
            Curve {
                name: "paper model k_r N / (M s^2 + B s + k_r)".into(),
                style: Style::Model,
                color: 1,
                points: model,
            },
        ],
    )?;
    let f = exp02_closed_loop_fr::analytic();
    let mut curves = Vec::new();
    for (k, (c, m)) in [
        (vlca_protocol::ForceController::PdM, Controller::PdM),
        (vlca_protocol::ForceController::PidM, Controller::PidM),
        (vlca_protocol::ForceController::PdMDob, Controller::PdMDob),
    ]
    .into_iter()
    .enumerate()
    {
        if let Ok(pts) = closed_loop::measured(c) {
            curves.push(Curve {
                name: format!("{} measured", m.name()),
                style: Style::Measured,
                color: k,
                points: pts.iter().map(|x| (x.hz, x.h)).collect(),
            });
            curves.push(Curve {
                name: format!("{} analytic", m.name()),
                style: Style::Model,
                color: k,
                points: closed_loop::grid()
                    .into_iter()
                    .map(|hz| (hz, f.closed_loop(m, w(hz))))
                    .collect(),
            });
        }
    }
    bode_png(
        &dir.join("exp02_closed_loop_bode.png"),
        "Experiment 2: F_k / F_r, measured and analytic (implementation's loop delay)",
        &curves,
    )?;
    println!("wrote {}", dir.display());
    Ok(())
}
