//! Hostile inputs to the `vlca` binary, as a user types them: every bad number, name or pipe
//! ends with a clear message and the documented exit code (docs/host.md, "Exit codes"), never
//! a panic (101), an abort or a silent acceptance. Each test runs on a bus prefix of its own.

use std::io::{BufRead, BufReader};
use std::process::{Output, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{prefix, realtime, vlca, Killed};

fn run(prefix: &str, args: &[&str]) -> Output {
    vlca(prefix, args).output().expect("vlca runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Asserts exit 2 and a stderr message that holds every piece of `needles`, and no panic.
fn assert_usage(prefix: &str, args: &[&str], needles: &[&str]) {
    let out = run(prefix, args);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: no `{n}` in: {err}");
    }
}

#[test]
fn bad_durations_and_speeds_exit_2_naming_the_option_and_range() {
    let p = prefix("numbers");
    let commands: [&[&str]; 6] = [
        &["stream"],
        &["record", "--out", "unused.mcap"],
        &["sim"],
        &["demo"],
        &["sysid"],
        &["monitor"],
    ];
    for cmd in commands {
        for bad in ["inf", "1e300", "-1", "NaN"] {
            let args = [cmd, &["--duration", bad]].concat();
            assert_usage(&p, &args, &["--duration", "accepted range", "1e6 s"]);
        }
    }
    for cmd in [&["sim"][..], &["replay", "unused.mcap"][..]] {
        let args = [cmd, &["--speed", "1e-300"]].concat();
        assert_usage(&p, &args, &["--speed", "accepted range", "0.001..=1000"]);
    }
}

#[test]
fn stream_refuses_cycle_counts_it_cannot_hold() {
    let p = prefix("cycles");
    // 10^11 cycles: this allocated 800 GB and aborted. Refused by the duration range now.
    assert_usage(
        &p,
        &["stream", "--duration", "1e7", "--rate-hz", "10000"],
        &["--duration", "accepted range"],
    );
    // Within the duration range but 10^9 cycles: refused by the cycle bound.
    assert_usage(
        &p,
        &["stream", "--duration", "1e5", "--rate-hz", "10000"],
        &["cycles", "at most 1e7"],
    );
    assert_usage(
        &p,
        &["stream", "--rate-hz", "1e9"],
        &["--rate-hz", "accepted range"],
    );
}

#[test]
fn bad_prefixes_and_bus_names_exit_2() {
    let p = prefix("names");
    assert_usage(&p, &["--prefix", "a/b", "scan"], &["--prefix", "`/`"]);
    assert_usage(&p, &["--prefix", "", "scan"], &["--prefix", "empty"]);
    let out = vlca("a/b", &["scan"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("VLCA_BUS_PREFIX"));
    let long = format!("iceoryx2:{}", "b".repeat(240));
    assert_usage(&p, &["--bus", &long, "scan"], &["--bus", "at most 255"]);
    // The longest that fits is accepted (and finds no node: exit 5, not 2 or 3).
    let fits = format!("iceoryx2:{}", "b".repeat(247 - p.len()));
    let out = run(&p, &["--bus", &fits, "scan", "--window-ms", "20"]);
    assert_eq!(out.status.code(), Some(5), "{}", text(&out.stderr));
}

#[test]
fn monitor_refuses_unknown_message_names() {
    let p = prefix("only");
    assert_usage(
        &p,
        &["monitor", "--only", "Telemetry,Bogus", "--duration", "0.1"],
        &["Bogus", "possible values", "ForceSetpoint"],
    );
    let out = run(
        &p,
        &["monitor", "--only", "Telemetry", "--duration", "0.05"],
    );
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
}

#[test]
fn joint_targets_outside_the_joint_range_are_refused() {
    let p = prefix("joint");
    for mode in ["joint-position", "impedance"] {
        assert_usage(
            &p,
            &["stream", "--mode", mode, "--wave", "sine:100:1"],
            &["joint angle", "pi"],
        );
    }
}

#[test]
fn a_closed_output_pipe_ends_quietly() {
    let p = prefix("pipe");
    for args in [&["param", "list"][..], &["--json", "param", "list"][..]] {
        let mut child = vlca(&p, args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // The reader goes away before the first write (the process is still starting).
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = text(&out.stderr);
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{err}"
        );
        assert_ne!(out.status.code(), Some(101), "{err}");
    }
}

#[test]
fn json_errors_are_objects_on_stdout_with_the_exit_code() {
    let p = prefix("json");
    let cases: [(&[&str], i32, &str); 4] = [
        (&["--json", "scan", "--window-ms", "20"], 5, "no_node"),
        (&["--json", "monitor", "--duration", "-1"], 2, "usage"),
        (&["--json", "param", "get", "no_such_parameter"], 2, "usage"),
        (&["replay", "/nonexistent/x.mcap", "--json"], 4, "file"),
    ];
    for (args, code, kind) in cases {
        let out = run(&p, args);
        assert_eq!(out.status.code(), Some(code), "{args:?}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}): {}", text(&out.stdout)));
        assert_eq!(v["error"]["code"], code, "{args:?}");
        assert_eq!(v["error"]["kind"], kind, "{args:?}");
        assert!(v["error"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty()));
    }
}

#[test]
fn param_list_says_when_each_parameter_may_change() {
    let p = prefix("params");
    let out = run(&p, &["param", "list"]);
    let t = text(&out.stdout);
    assert!(t.lines().next().unwrap_or("").contains("may change"), "{t}");
    let row = |name: &str| {
        t.lines()
            .find(|l| l.contains(name))
            .unwrap_or("")
            .to_string()
    };
    assert!(row("force_kp").contains("any time"));
    assert!(row("current_kp").contains("while disabled"));
    assert!(row("current_limit_a").contains("only lower while enabled"));
    assert!(row("current_offset_a_a").contains("read-only"));
    let out = run(&p, &["param", "list", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v.as_array().unwrap();
    assert!(rows.iter().all(|r| r["may_change"].is_string()));
    let kp = rows.iter().find(|r| r["name"] == "force_kp").unwrap();
    assert_eq!(kp["may_change"], "any_time");
}

/// Runs `vlca scan` until it exits with `want` or `timeout` passes; the last output.
fn scan_until(p: &str, want: i32, timeout: Duration) -> Output {
    let start = Instant::now();
    loop {
        let out = run(p, &["scan"]);
        if out.status.code() == Some(want) || start.elapsed() > timeout {
            return out;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn two_sims_with_one_seed_are_reported_as_a_duplicate() {
    let _rt = realtime();
    let p = prefix("twins");
    let spawn = || {
        Killed(
            vlca(&p, &["sim", "--model", "actuator", "--duration", "60"])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap(),
        )
    };
    let mut a = spawn();
    // The first announces the bus with its prefix.
    let mut line = String::new();
    // Kept open until the end: the sim may write more to stderr.
    let mut announce = BufReader::new(a.0.stderr.take().unwrap());
    announce.read_line(&mut line).unwrap();
    assert!(
        line.contains(&format!("iceoryx2:vlca (prefix {p})")),
        "{line}"
    );
    let _b = spawn();
    // Same seed, same node id, two processes: two instances, so scan reports the duplicate.
    let out = scan_until(&p, 7, Duration::from_secs(30));
    let t = text(&out.stdout);
    assert_eq!(out.status.code(), Some(7), "{t}\n{}", text(&out.stderr));
    assert!(t.contains("DUPLICATE ID"), "{t}");
    assert!(text(&out.stderr).contains("two nodes answer as node 1"));
    drop(announce);
    drop(a);
}

#[test]
fn monitor_into_a_closed_pipe_ends_quietly() {
    let _rt = realtime();
    let p = prefix("head");
    let _sim = Killed(
        vlca(&p, &["sim", "--model", "actuator", "--duration", "60"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // `vlca monitor --format table --json | head -n 1`, with timestamps in the table rows.
    let mut mon = vlca(&p, &["--json", "monitor", "--format", "table"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The first row is read on a thread, so that a silent monitor fails the test in bounded
    // time; the reader (the pipe's only read end) is dropped with the thread.
    let stdout = mon.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let Ok(line) = rx.recv_timeout(Duration::from_secs(20)) else {
        let _ = mon.kill();
        panic!("monitor printed no table row within 20 s");
    };
    let row: serde_json::Value = serde_json::from_str(&line).expect("a JSON table row");
    assert!(row["t_s"].as_f64().is_some_and(|t| t > 0.0), "{line}");
    assert_eq!(row["node"], 1);
    let start = Instant::now();
    let status = loop {
        if let Some(s) = mon.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(10) {
            let _ = mon.kill();
            panic!("monitor kept running after its reader went away");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut mon.stderr.take().unwrap(), &mut err).unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_ne!(status.code(), Some(101), "{err}");
}
