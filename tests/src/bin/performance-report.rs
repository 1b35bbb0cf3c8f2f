//! Reruns the benches and writes their figures into `docs/performance.md` between its markers
//! (`<!-- performance-report: NAME -->`), the way `validation-report` writes the paper table.
//!
//! ```text
//! cargo run -p vlca-tests --bin performance-report                 # every section
//! cargo run -p vlca-tests --bin performance-report -- --only sim,host --runs 5
//! cargo run -p vlca-tests --bin performance-report -- --check      # deterministic only
//! cargo run -p vlca-tests --bin performance-report -- --check --only sizes \
//!     --sizes-from build-all.txt                                             # what CI runs
//! ```
//!
//! Sections: `sizes` (board images, `firmware/boards/build-all.sh`), `pil` (QEMU instruction
//! counts, `vlca_pil::bench`), and the wall-clock ones `firmware` (criterion, `cargo bench -p
//! vlca-firmware --bench steps`), `sim` (`cargo bench -p vlca-sim --bench throughput`), `host`
//! (`cargo bench -p vlca-host --bench host_bench`) and `multibus` (`cargo bench -p vlca-host
//! --bench multibus_bench`). A wall-clock section runs its bench `--runs` times (default 3) and
//! reports the median with the lowest and highest, with the load average before and after; it
//! is never checked, because a shared machine's timings are not reproducible. `--check` compares
//! the deterministic sections with the document and fails when they differ.

use anyhow::{bail, Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use vlca_tests::perf::{self, Stat};

const SECTIONS: [&str; 6] = ["sizes", "pil", "firmware", "sim", "host", "multibus"];
const DETERMINISTIC: [&str; 2] = ["sizes", "pil"];

struct Args {
    only: Vec<String>,
    runs: usize,
    check: bool,
    sizes_from: Option<PathBuf>,
}

fn args() -> Result<Args> {
    let mut a = Args {
        only: Vec::new(),
        runs: 3,
        check: false,
        sizes_from: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(x) = it.next() {
        match x.as_str() {
            "--check" => a.check = true,
            "--only" => {
                let list = it.next().context("--only takes a list, e.g. sim,host")?;
                for s in list.split(',').map(str::trim) {
                    if !SECTIONS.contains(&s) {
                        bail!(
                            "--only: no section {s:?} (sections: {})",
                            SECTIONS.join(", ")
                        );
                    }
                    a.only.push(s.to_string());
                }
            }
            "--runs" => {
                let n = it.next().context("--runs takes a count")?;
                a.runs = n
                    .parse()
                    .ok()
                    .filter(|n| (1..=50).contains(n))
                    .with_context(|| format!("--runs: {n:?} is not a count from 1 to 50"))?;
            }
            "--sizes-from" => {
                a.sizes_from = Some(it.next().context("--sizes-from takes a file")?.into());
            }
            other => bail!("unknown argument {other:?} (see the file's documentation)"),
        }
    }
    if a.only.is_empty() {
        a.only = SECTIONS
            .iter()
            .filter(|s| !a.check || DETERMINISTIC.contains(s))
            .map(|s| s.to_string())
            .collect();
    }
    if a.check {
        if let Some(s) = a.only.iter().find(|s| !DETERMINISTIC.contains(&s.as_str())) {
            bail!("--check: section {s:?} is wall-clock, and wall-clock figures are never checked");
        }
    }
    Ok(a)
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".into())
}

fn run(cmd: &mut Command) -> Result<String> {
    let out = cmd
        .current_dir(root())
        .output()
        .with_context(|| format!("starting {cmd:?}"))?;
    if !out.status.success() {
        bail!(
            "{cmd:?} failed ({}):\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

fn sizes(a: &Args) -> Result<String> {
    let text = match &a.sizes_from {
        Some(p) => std::fs::read_to_string(p).with_context(|| p.display().to_string())?,
        None => run(Command::new("bash")
            .arg("firmware/boards/build-all.sh")
            .env("BOARDS_LINT", "0"))?,
    };
    let rows = perf::parse_size_table(&text)?;
    if rows.is_empty() {
        bail!("no size rows in the build-all.sh output");
    }
    Ok(perf::size_table(&rows))
}

fn pil() -> Result<String> {
    let c = vlca_pil::bench::run()?;
    if !c.enabled {
        bail!("the timed steps did not take the enabled path");
    }
    Ok(c.performance_table())
}

/// `runs` runs of a bench that writes `VLCA_BENCH_OUT`.
fn bench_runs(runs: usize, args: &[&str]) -> Result<BTreeMap<String, Stat>> {
    let dir = std::env::temp_dir().join(format!("vlca-perf-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut all = Vec::new();
    for k in 0..runs {
        let out = dir.join(format!("run{k}.tsv"));
        let _ = std::fs::remove_file(&out);
        eprintln!("  run {} of {runs}: cargo {}", k + 1, args.join(" "));
        run(Command::new("cargo").args(args).env("VLCA_BENCH_OUT", &out))?;
        let text = std::fs::read_to_string(&out)
            .with_context(|| format!("the bench wrote no figures ({})", out.display()))?;
        all.push(perf::parse_bench_out(&text)?);
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(perf::collect(&all))
}

fn criterion_median_ns(target: &Path, id: &str) -> Result<f64> {
    let p = target.join("criterion").join(id).join("new/estimates.json");
    let text = std::fs::read_to_string(&p).with_context(|| p.display().to_string())?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| p.display().to_string())?;
    v["median"]["point_estimate"]
        .as_f64()
        .with_context(|| format!("{}: no median.point_estimate", p.display()))
}

fn firmware(runs: usize) -> Result<BTreeMap<String, Stat>> {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("target"));
    let mut all = Vec::new();
    for k in 0..runs {
        eprintln!(
            "  run {} of {runs}: cargo bench -p vlca-firmware --bench steps",
            k + 1
        );
        run(Command::new("cargo").args(["bench", "-p", "vlca-firmware", "--bench", "steps"]))?;
        let mut m = BTreeMap::new();
        for id in ["current_step", "force_step"] {
            m.insert(id.to_string(), criterion_median_ns(&target, id)?);
        }
        all.push(m);
    }
    Ok(perf::collect(&all))
}

/// A table row: label, the bench's key, decimals.
type Row = (&'static str, &'static str, usize);

fn wall_section(name: &str, runs: usize) -> Result<String> {
    let before = load_average();
    let (stats, rows, header): (_, &[Row], &str) = match name {
        "firmware" => (
            firmware(runs)?,
            &[
                (
                    "`current_step` on the host, ns (criterion median)",
                    "current_step",
                    1,
                ),
                (
                    "`force_step` (PD_m + DOB, force mode) on the host, ns",
                    "force_step",
                    1,
                ),
            ],
            "quantity",
        ),
        "sim" => (
            bench_runs(runs, &["bench", "-p", "vlca-sim", "--bench", "throughput"])?,
            &[
                (
                    "one actuator, firmware in the loop: × real time per CPU second (goal 200)",
                    "actuator_cpu",
                    1,
                ),
                ("the same, × real time per wall second", "actuator_wall", 1),
                (
                    "two-DOF leg, two actuators and host OSC: × real time per CPU second (goal 50)",
                    "leg_cpu",
                    1,
                ),
                ("the same, × real time per wall second", "leg_wall", 1),
                (
                    "plain RK4 baseline on the same linear plant, × real time per CPU second",
                    "rk4_cpu",
                    1,
                ),
            ],
            "run (each bench run: the median of its five repeats)",
        ),
        "host" => (
            bench_runs(runs, &["bench", "-p", "vlca-host", "--bench", "host_bench"])?,
            &[
                ("1 kHz command period jitter p50, µs", "jitter_p50_us", 1),
                ("1 kHz command period jitter p99, µs", "jitter_p99_us", 1),
                (
                    "command → telemetry round trip over iceoryx2, another process, p50, µs",
                    "rtt_p50_us",
                    1,
                ),
                ("the same, p99, µs (goal ≤ 100)", "rtt_p99_us", 1),
                ("round trips lost of 5000", "rtt_lost", 0),
                (
                    "iceoryx2 frames per second, send + receive in one thread",
                    "iceoryx2_frames_per_s",
                    0,
                ),
                (
                    "python-can `virtual` frames per second (feature `python`)",
                    "python_can_frames_per_s",
                    0,
                ),
            ],
            "quantity",
        ),
        "multibus" => (
            bench_runs(
                runs,
                &["bench", "-p", "vlca-host", "--bench", "multibus_bench"],
            )?,
            &[
                ("A, 1 bus × 4: jitter p50, µs", "a_jitter_p50_us", 1),
                ("A: jitter p99, µs", "a_jitter_p99_us", 1),
                ("A: command → telemetry p50, µs", "a_latency_p50_us", 1),
                ("A: command → telemetry p99, µs", "a_latency_p99_us", 1),
                (
                    "B, 3 buses × 4: worst bus's jitter p99, µs",
                    "b_jitter_p99_worst_us",
                    1,
                ),
                (
                    "B: worst bus's command → telemetry p99, µs",
                    "b_latency_p99_worst_us",
                    1,
                ),
                (
                    "B: spread of one cycle's first sends across the buses, p99, µs",
                    "b_skew_p99_us",
                    1,
                ),
                (
                    "ratio B worst bus / A, p99 jitter (goal ≤ 2)",
                    "ratio_jitter_p99",
                    2,
                ),
                (
                    "ratio B worst bus / A, p99 latency (goal ≤ 2)",
                    "ratio_latency_p99",
                    2,
                ),
                ("answers received (of 80 000 per run)", "answers", 0),
            ],
            "quantity",
        ),
        other => bail!("no wall-clock section {other}"),
    };
    let after = load_average();
    let mut body = perf::stat_table(header, &stats, rows);
    body.push_str(&format!(
        "\n{runs} run(s) of the bench; load average {before} before and {after} after.\n"
    ));
    Ok(body)
}

fn main() -> Result<()> {
    let a = args()?;
    let path = root().join("docs/performance.md");
    let mut doc =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut stale = Vec::new();
    for name in &a.only {
        eprintln!("==> {name}");
        let body = match name.as_str() {
            "sizes" => sizes(&a)?,
            "pil" => pil()?,
            wall => wall_section(wall, a.runs)?,
        };
        println!("## {name}\n{body}");
        if a.check {
            if perf::section(&doc, name)? != body.trim_matches('\n') {
                stale.push(name.clone());
            }
        } else {
            // Written after every section, so that a bench failing later loses nothing.
            doc = perf::replace_section(&doc, name, &body)?;
            std::fs::write(&path, &doc).with_context(|| format!("writing {}", path.display()))?;
        }
    }
    if a.check {
        if !stale.is_empty() {
            bail!(
                "docs/performance.md is stale in {stale:?}: run `cargo run -p vlca-tests --bin \
                 performance-report -- --only {}`",
                stale.join(",")
            );
        }
        println!("docs/performance.md is fresh in {:?}", a.only);
    } else {
        println!("wrote {}", path.display());
    }
    Ok(())
}
