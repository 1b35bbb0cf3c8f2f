//! End to end, as a user runs it: `vlca sim` in one process, `vlca record` in a second and
//! `vlca stream` in a third, on a bus prefix of their own; then the recording is read back
//! with the `mcap` crate and with the Python `mcap` package. Also `vlca sysid` against the
//! simulator, which must recover the plant of docs/paper.md section 1 within 10 %.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const VLCA: &str = env!("CARGO_BIN_EXE_vlca");

/// The tests that run a real-time simulator take turns: on a 2-core machine, two paced
/// simulators and their hosts spinning at once would measure the scheduler, not vlca.
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn realtime() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("e2e-{tag}-{}-{nanos:x}", std::process::id())
}

fn vlca(prefix: &str, args: &[&str]) -> Command {
    let mut c = Command::new(VLCA);
    c.env("VLCA_BUS_PREFIX", prefix).args(args);
    c
}

struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vlca-e2e-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn venv_python() -> Option<PathBuf> {
    let venv = vlca_host::transport::python_can::find_venv()?;
    let py = venv.join("bin/python");
    py.is_file().then_some(py)
}

fn wait_ok(mut c: Child, timeout: Duration, what: &str) -> std::process::Output {
    let start = Instant::now();
    loop {
        if let Some(_st) = c.try_wait().unwrap() {
            let out = c.wait_with_output().unwrap();
            assert!(
                out.status.success(),
                "{what} failed: {:?}\nstdout: {}\nstderr: {}",
                out.status,
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            return out;
        }
        if start.elapsed() > timeout {
            let _ = c.kill();
            panic!("{what} did not finish within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn check_with_python(file: &Path, min_frames: u64) {
    let Some(py) = venv_python() else {
        // CI (scripts/test.sh) always provides the venv: there a missing one is a failure.
        assert!(
            std::env::var_os("CI").is_none(),
            "CI without the .venv holding `mcap`"
        );
        println!("SKIPPED python mcap check: no venv with the mcap package (.venv)");
        return;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/check_mcap.py");
    let out = Command::new(py)
        .arg(script)
        .arg(file)
        .arg(min_frames.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python mcap check failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!(
        "python mcap: {}",
        String::from_utf8_lossy(&out.stdout).trim()
    );
}

#[test]
fn sim_stream_and_record_in_three_processes() {
    let _turn = realtime();
    let p = prefix("stream");
    let dir = tmpdir("stream");
    let file = dir.join("e2e.mcap");
    let _sim = Killed(
        vlca(&p, &["sim", "--model", "actuator", "--duration", "30"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let rec = vlca(
        &p,
        &[
            "record",
            "--out",
            file.to_str().unwrap(),
            "--duration",
            "4",
            "--json",
        ],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    // Let the recorder attach before the first setpoint goes out.
    std::thread::sleep(Duration::from_millis(800));
    let stream = vlca(
        &p,
        &[
            "stream",
            "--node",
            "1",
            "--mode",
            "force",
            "--wave",
            "sine:200:2:100",
            "--duration",
            "2",
            "--json",
        ],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let out = wait_ok(stream, Duration::from_secs(30), "vlca stream");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stream --json output");
    assert_eq!(v["pacing"]["cycles"], 2000, "{v}");
    assert!(v["frames_rx"].as_u64().unwrap() > 1000, "{v}");
    assert_eq!(v["faults"].as_array().map(Vec::len), Some(0), "{v}");
    wait_ok(rec, Duration::from_secs(30), "vlca record");

    let info = vlca_host::record::inspect(&file).unwrap();
    let setpoints = info
        .topics
        .get("/vlca/node1/ForceSetpoint")
        .copied()
        .unwrap_or(0);
    assert_eq!(
        setpoints, 2000,
        "every setpoint recorded: {:?}",
        info.topics
    );
    let telemetry = info
        .topics
        .get("/vlca/node1/Telemetry")
        .copied()
        .unwrap_or(0);
    assert!(telemetry > 1500, "{:?}", info.topics);
    assert!(
        info.topics.contains_key("/vlca/node1/Nmt"),
        "{:?}",
        info.topics
    );
    // The node followed the sine: the elastomer force reached well above the 100 N offset.
    let snaps = vlca_host::record::read_topic(&file, "/vlca/node1/TelemetrySnapshot").unwrap();
    let peak = snaps
        .iter()
        .filter_map(|(_, s)| s["force_n"].as_f64())
        .fold(f64::MIN, f64::max);
    assert!(peak > 200.0, "peak force {peak} N");
    check_with_python(&file, info.topics["/vlca/frames"]);
    // The recording plots, and replays onto the live simulator (host frames only).
    let png = dir.join("force.png");
    let out = vlca(
        &p,
        &[
            "plot",
            file.to_str().unwrap(),
            "--field",
            "force_n,joint_pos_rad",
            "-o",
            png.to_str().unwrap(),
        ],
    )
    .output()
    .unwrap();
    assert!(out.status.success(), "{out:?}");
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
    let out = vlca(
        &p,
        &["replay", file.to_str().unwrap(), "--speed", "4", "--json"],
    )
    .output()
    .unwrap();
    assert!(out.status.success(), "{out:?}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // The protocol check's version query, 2000 setpoints, the enable and the disable.
    assert_eq!(v["frames_sent"], 2003, "{v}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn sysid_recovers_the_simulated_plant_within_ten_percent() {
    let _turn = realtime();
    let p = prefix("sysid");
    let dir = tmpdir("sysid");
    let _sim = Killed(
        // Half real time: the host answers each 1 ms tick within 2 ms of wall time, so a busy
        // shared CI machine does not turn scheduling delays into phase errors of the fit.
        vlca(
            &p,
            &[
                "sim",
                "--model",
                "actuator",
                "--duration",
                "60",
                "--speed",
                "0.5",
            ],
        )
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap(),
    );
    let run = vlca(
        &p,
        &[
            "sysid",
            "--duration",
            "8",
            "--f0",
            "2",
            "--f1",
            "60",
            "--out",
            dir.to_str().unwrap(),
            "--json",
        ],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let out = wait_ok(run, Duration::from_secs(60), "vlca sysid");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let fit = &v["fit"];
    // docs/paper.md section 1: k_r 5.5e6 N/m, b_r 2.0e4 N s/m, M = J_m N_m^2 + m_r = 419.1 kg.
    for (name, truth) in [
        ("k_r_n_per_m", 5.5e6),
        ("b_r_ns_per_m", 2.0e4),
        ("reflected_mass_kg", 419.1),
    ] {
        let got = fit[name].as_f64().unwrap();
        let rel = (got - truth).abs() / truth;
        println!(
            "{name}: {got:.4e} (paper {truth:.4e}, {:.1} %)",
            rel * 100.0
        );
        assert!(rel < 0.10, "{name} {got} vs {truth}: {fit}");
    }
    let png = std::fs::read(dir.join("bode.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn clear_errors_and_exit_codes() {
    let p = prefix("errors");
    // Nobody on this bus: the node does not answer (exit 5), no panic.
    let out = vlca(&p, &["param", "get", "force_kp", "--node", "3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(5), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("did not answer") && !err.contains("panicked"),
        "{err}"
    );
    // A bad bus spec is a usage error.
    let out = vlca(&p, &["--bus", "usb:1", "scan"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    // A missing file is a file error.
    let out = vlca(&p, &["plot", "/nonexistent/x.mcap"]).output().unwrap();
    assert_eq!(out.status.code(), Some(4), "{out:?}");
    // An unknown parameter name is a usage error, with a hint.
    let out = vlca(&p, &["param", "get", "no_such_param"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("vlca param list"));
    // SocketCAN on a machine without AF_CAN: a bus error that says so.
    let out = vlca(&p, &["--bus", "socketcan:vcan0", "scan"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3), "{out:?}");
    // Every subcommand has --help.
    for sub in [
        "demo", "sim", "stream", "monitor", "scan", "param", "enable", "disable", "clear", "estop",
        "record", "replay", "sysid", "plot", "flash",
    ] {
        let out = vlca(&p, &[sub, "--help"]).output().unwrap();
        assert!(out.status.success(), "{sub} --help");
    }
}

#[test]
fn param_set_rejection_is_reported() {
    let _turn = realtime();
    let p = prefix("param");
    let _sim = Killed(
        vlca(&p, &["sim", "--model", "actuator", "--duration", "30"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(1000));
    let out = vlca(&p, &["param", "set", "force_kp", "4.5", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let out = vlca(&p, &["param", "get", "force_kp", "--json"])
        .output()
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["value"], 4.5);
    // Out of range (force_kp is 0..=100): the node refuses, exit 6.
    let out = vlca(&p, &["param", "set", "force_kp", "1000"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(6), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("out_of_range"));
    let out = vlca(&p, &["scan", "--json"]).output().unwrap();
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["nodes"][0]["node"], 1, "{v}");
    assert_eq!(v["nodes"][0]["hash_matches"], true, "{v}");
}
