//! End to end, as a user runs it: `vlca sim` in one process, `vlca record` in a second and
//! `vlca stream` in a third, on a bus prefix of their own; then the recording is read back
//! with the `mcap` crate and with the Python `mcap` package. Also `vlca sysid` against the
//! simulator, which must recover the plant of docs/paper.md section 1 within 10 %.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use vlca_host::record::OnCorrupt;

mod common;

use common::{elf_with, prefix, realtime, vlca, Killed, VLCA};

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

/// Runs `tests/py/check_mcap.py` on `file` (with `extra` arguments); its JSON result, or `None`
/// when there is no venv with the `mcap` package outside CI.
fn python_check(file: &Path, min_frames: u64, extra: &[&str]) -> Option<serde_json::Value> {
    let Some(py) = venv_python() else {
        // CI (scripts/test.sh) always provides the venv: there a missing one is a failure.
        assert!(
            std::env::var_os("CI").is_none(),
            "CI without the .venv holding `mcap`"
        );
        println!("SKIPPED python mcap check: no venv with the mcap package (.venv)");
        return None;
    };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/check_mcap.py");
    let out = Command::new(py)
        .arg(script)
        .arg(file)
        .arg(min_frames.to_string())
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python mcap check failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    println!("python mcap: {}", text.trim());
    Some(serde_json::from_str(&text).expect("check_mcap.py prints JSON"))
}

fn check_with_python(file: &Path, min_frames: u64) {
    python_check(file, min_frames, &[]);
}

fn unix_ns() -> u64 {
    vlca_host::session::unix_ns()
}

/// Waits for `c` up to `timeout`, killing it then (a reader that never returns is a failure, not
/// a hung test run); returns its output.
fn output_within(mut c: Child, timeout: Duration, what: &str) -> std::process::Output {
    let start = Instant::now();
    while c.try_wait().unwrap().is_none() {
        if start.elapsed() > timeout {
            let _ = c.kill();
            let _ = c.wait();
            panic!("{what} did not finish within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    c.wait_with_output().unwrap()
}

fn json_of(out: &std::process::Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "no JSON ({e}): {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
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

    let info = vlca_host::record::inspect(&file, OnCorrupt::Refuse).unwrap();
    assert_eq!(info.damage, None, "a clean stop leaves a clean file");
    // The virtual bus runs CAN FD: the setpoints went in their FD form, with a counter.
    let setpoints = info
        .topics
        .get("/vlca/node1/ForceSetpointFd")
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
    let snaps =
        vlca_host::record::read_topic(&file, "/vlca/node1/TelemetrySnapshot", OnCorrupt::Refuse)
            .unwrap()
            .value;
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

/// Requirement "recordings killed mid-run" (docs/reliability.md, "Host and tools:
/// recordings"): `vlca record` killed with SIGKILL a few seconds in leaves a file from which
/// `vlca plot`, the `mcap` crate and the Python `mcap` package recover everything older than
/// one second before the kill.
#[test]
fn a_recorder_killed_mid_run_loses_at_most_the_last_second() {
    let _turn = realtime();
    let p = prefix("kill");
    let dir = tmpdir("kill");
    let file = dir.join("killed.mcap");
    std::fs::remove_file(&file).ok();
    let _sim = Killed(
        vlca(&p, &["sim", "--model", "actuator", "--duration", "30"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(800));
    let started_ns = unix_ns();
    let mut rec = vlca(&p, &["record", "--out", file.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // A kill time that differs from run to run (2.5 to 4 s in), so no chunk boundary is
    // favoured.
    let wait_ms = 2500 + u64::from(started_ns as u32 % 1500);
    std::thread::sleep(Duration::from_millis(wait_ms));
    let kill_ns = unix_ns();
    rec.kill().unwrap();
    rec.wait().unwrap();

    let png = dir.join("killed.png");
    let out = vlca(
        &p,
        &[
            "plot",
            file.to_str().unwrap(),
            "--field",
            "force_n",
            "-o",
            png.to_str().unwrap(),
            "--json",
        ],
    )
    .output()
    .unwrap();
    assert!(out.status.success(), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("recovered") && err.contains("of a truncated recording"),
        "{err}"
    );
    let v = json_of(&out);
    assert_eq!(v["damage"]["truncated"], true, "{v}");

    let info = vlca_host::record::inspect(&file, OnCorrupt::Refuse).unwrap();
    let d = info.damage.clone().expect("reported as truncated");
    let last = d.last_log_time_ns.expect("messages recovered");
    let lost_ms = kill_ns.saturating_sub(last) as f64 * 1e-6;
    let len = std::fs::metadata(&file).unwrap().len();
    println!(
        "killed after {wait_ms} ms: recovered {} messages, {} of {len} bytes; last message {lost_ms:.0} ms before the kill; {} bytes unreadable",
        d.messages_recovered, d.readable_bytes, d.unreadable_bytes
    );
    assert!(lost_ms < 1000.0, "{lost_ms} ms lost");
    // Everything before is there: frames from the start, without a hole.
    let frames = vlca_host::record::read_frames(&file, OnCorrupt::Refuse)
        .unwrap()
        .value;
    let first = frames.first().expect("frames").0;
    assert!(first.saturating_sub(started_ns) < 1_500_000_000);
    let gap = frames
        .windows(2)
        .map(|w| w[1].0.saturating_sub(w[0].0))
        .max()
        .unwrap_or(0);
    assert!(gap < 200_000_000, "a {} ms hole", gap / 1_000_000);
    if let Some(py) = python_check(&file, 1000, &["--truncated"]) {
        assert_eq!(py["messages"], d.messages_recovered, "{py}");
        assert_eq!(py["last_log_time_ns"], last, "{py}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// SIGINT (Ctrl-C) stops `vlca record` with a complete file: summary, footer, exit 0.
#[test]
fn a_recorder_stopped_by_sigint_writes_a_complete_file() {
    let _turn = realtime();
    let p = prefix("sigint");
    let dir = tmpdir("sigint");
    let file = dir.join("stopped.mcap");
    std::fs::remove_file(&file).ok();
    let _sim = Killed(
        vlca(&p, &["sim", "--model", "actuator", "--duration", "30"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(800));
    let rec = vlca(&p, &["record", "--out", file.to_str().unwrap(), "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(2000));
    let sent = Command::new("kill")
        .args(["-INT", &rec.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
    let out = wait_ok(rec, Duration::from_secs(20), "vlca record after SIGINT");
    let v = json_of(&out);
    assert!(v["info"]["damage"].is_null(), "{v}");
    let info = vlca_host::record::inspect(&file, OnCorrupt::Refuse).unwrap();
    assert_eq!(info.damage, None);
    assert!(info.topics["/vlca/frames"] > 1000, "{:?}", info.topics);
    check_with_python(&file, 1000);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn record_refuses_to_overwrite_without_force() {
    let p = prefix("overwrite");
    let dir = tmpdir("overwrite");
    let file = dir.join("precious.mcap");
    std::fs::write(&file, b"precious").unwrap();
    let out = vlca(
        &p,
        &[
            "record",
            "--out",
            file.to_str().unwrap(),
            "--duration",
            "0.2",
        ],
    )
    .output()
    .unwrap();
    assert_eq!(out.status.code(), Some(4), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--force"));
    assert_eq!(std::fs::read(&file).unwrap(), b"precious");
    let out = vlca(
        &p,
        &[
            "record",
            "--out",
            file.to_str().unwrap(),
            "--duration",
            "0.2",
            "--force",
        ],
    )
    .output()
    .unwrap();
    assert!(out.status.success(), "{out:?}");
    assert!(vlca_host::record::inspect(&file, OnCorrupt::Refuse).is_ok());
    std::fs::remove_dir_all(&dir).ok();
}

/// A recording made with the library as `vlca record` makes it: one node's 1 kHz telemetry
/// (winding 40 °C) and a force setpoint every 10 ms, for one second.
fn library_recording(path: &Path) {
    use vlca_protocol::{encode, Message, NodeId, Telemetry, TelemetrySnapshot};
    let node = NodeId::actuator(1).unwrap();
    let snap = TelemetrySnapshot {
        force_n: 50.0,
        winding_temp_c: 40.0,
        ..TelemetrySnapshot::default()
    };
    let mut rec = vlca_host::record::Recorder::create(path, "test").unwrap();
    for i in 0..1000u64 {
        let t = 1_000_000_000 + i * 1_000_000;
        let f = encode(
            node,
            &Message::Telemetry(Telemetry::from_snapshot(&snap, i as u32)),
            false,
        )
        .unwrap();
        rec.record(t, &f).unwrap();
        if i % 10 == 0 {
            let sp = Message::ForceSetpoint {
                force_n: 12.0,
                ff_n: 0.0,
            };
            rec.record(t + 1000, &encode(node, &sp, false).unwrap())
                .unwrap();
        }
    }
    rec.finish().unwrap();
}

/// Requirement "corruption must not pass silently": a flipped byte inside a chunk of a real
/// recording is refused by `plot`, `replay` and `stream --mcap` (exit 4, naming the chunk and
/// its offset), and skipped with a report by `plot --skip-corrupt`.
#[test]
fn a_flipped_chunk_byte_is_refused_by_every_reader() {
    let p = prefix("crc");
    let dir = tmpdir("crc");
    let good = dir.join("good.mcap");
    library_recording(&good);
    let mut bytes = std::fs::read(&good).unwrap();
    let pat = b"\"force_n\":12.0";
    let at = bytes
        .windows(pat.len())
        .position(|w| w == pat)
        .expect("a setpoint in the file")
        + pat.len()
        - 4;
    bytes[at] = b'9'; // 12.0 N becomes 92.0 N
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let badp = bad.to_str().unwrap();
    let png = dir.join("p.png");
    let pngp = png.to_str().unwrap();
    let topic = "/vlca/node1/ForceSetpoint";
    for (what, args) in [
        ("plot", vec!["plot", badp, "--topic", topic, "-o", pngp]),
        ("replay", vec!["replay", badp]),
        (
            "stream --mcap",
            vec![
                "stream", "--node", "1", "--mode", "force", "--mcap", badp, "--topic", topic,
            ],
        ),
    ] {
        let out = vlca(&p, &args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(4), "{what}: {out:?}");
        assert!(
            err.contains("corrupted chunk 0 at byte offset") && err.contains("CRC"),
            "{what}: {err}"
        );
        println!("{what} (byte {at} flipped): exit 4, {}", err.trim());
    }
    let out = vlca(
        &p,
        &[
            "plot",
            badp,
            "--topic",
            topic,
            "-o",
            pngp,
            "--skip-corrupt",
            "--json",
        ],
    )
    .output()
    .unwrap();
    assert!(out.status.success(), "{out:?}");
    let v = json_of(&out);
    let chunk = &v["damage"]["corrupt_chunks"][0];
    assert_eq!(chunk["index"], 0, "{v}");
    assert!(chunk["offset"].as_u64().unwrap() < at as u64, "{v}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("skipped corrupted chunk 0"));
    // The clean file plots, and its temperature starts where it was first reported, not at 0.
    let out = vlca(
        &p,
        &[
            "plot",
            good.to_str().unwrap(),
            "--field",
            "winding_temp_c,force_n",
            "-o",
            pngp,
            "--json",
        ],
    )
    .output()
    .unwrap();
    assert!(out.status.success(), "{out:?}");
    let v = json_of(&out);
    assert!(v["damage"].is_null(), "{v}");
    // Slot 7 (winding temperature) first arrives with the eighth telemetry frame.
    assert_eq!(v["points_per_field"]["winding_temp_c"], 1000 - 7, "{v}");
    assert_eq!(v["points_per_field"]["force_n"], 1000, "{v}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Requirement "no unbounded reads": a device or a pipe given as a recording or a waveform is
/// refused at once (exit 4), not read without end.
#[test]
fn a_device_is_not_read_as_a_file() {
    let p = prefix("devzero");
    for args in [
        vec!["plot", "/dev/zero"],
        vec!["replay", "/dev/zero"],
        vec!["stream", "--node", "1", "--mcap", "/dev/zero"],
        vec!["stream", "--node", "1", "--csv", "/dev/zero"],
    ] {
        let c = vlca(&p, &args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let out = output_within(c, Duration::from_secs(20), &args.join(" "));
        assert_eq!(out.status.code(), Some(4), "{args:?}: {out:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("not a regular file"),
            "{args:?}: {out:?}"
        );
    }
}

/// `vlca flash --dry-run --seal` writes nothing (a symlink where the sealed copy would go keeps
/// its target untouched) and its JSON says what would have happened.
#[test]
fn flash_dry_run_writes_nothing_and_says_so() {
    use vlca_image::{ChipId, Header, HEADER_LEN, HEADER_OFFSET};
    let dir = tmpdir("flash");
    let mut img = vec![0x5Au8; 4096];
    let hash = u64::from(vlca_protocol::PROTOCOL_HASH);
    img[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN]
        .copy_from_slice(&Header::unsealed(ChipId::Stm32g431cb, hash, [0, 1, 0]).to_bytes());
    let elf = dir.join("fw.elf");
    std::fs::write(&elf, elf_with(0x0800_0000, &img)).unwrap();
    let sealed = dir.join("fw.sealed.elf");
    let victim = dir.join("victim.txt");
    std::fs::write(&victim, b"must stay").unwrap();
    std::fs::remove_file(&sealed).ok();
    std::os::unix::fs::symlink(&victim, &sealed).unwrap();
    let out = Command::new(VLCA)
        .args([
            "flash",
            elf.to_str().unwrap(),
            "--dry-run",
            "--seal",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let v = json_of(&out);
    assert_eq!(v["dry_run"], true, "{v}");
    assert!(v["flashed"].is_null(), "{v}");
    assert_eq!(v["would_flash"], sealed.to_str().unwrap(), "{v}");
    assert_eq!(v["sealed_copy"]["written"], false, "{v}");
    assert_eq!(std::fs::read(&victim).unwrap(), b"must stay");
    assert!(std::fs::symlink_metadata(&sealed)
        .unwrap()
        .file_type()
        .is_symlink());
    std::fs::remove_dir_all(&dir).ok();
}
