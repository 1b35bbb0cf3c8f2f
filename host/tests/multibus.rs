//! Several buses from one host, end to end through the `vlca` binary and real iceoryx2: one
//! `vlca sim` serving several simulated buses, and `stream`, `record`, `enable`, `estop` and
//! `scan` over the bus map (`--bus NAME=SPEC`, `--robot FILE`). Each test has its own bus
//! prefix.

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::Duration;

use vlca_host::record::{inspect, read_topic, OnCorrupt};

mod common;

use common::{prefix, realtime, vlca, wait_output, Killed};

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vlca-multibus-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `--bus busK=iceoryx2:busK` for K in 1..=n: the map `vlca sim --buses n` serves.
fn bus_args(n: usize) -> Vec<String> {
    (1..=n)
        .flat_map(|k| ["--bus".to_string(), format!("bus{k}=iceoryx2:bus{k}")])
        .collect()
}

fn run(p: &str, args: &[String], timeout_s: u64, what: &str) -> Output {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let child = vlca(p, &args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_output(child, Duration::from_secs(timeout_s), what)
}

fn ok_json(out: &Output, what: &str) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{what} failed: {:?}\nstdout: {}\nstderr: {}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{what}: no JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

fn sim(p: &str, args: &[&str]) -> Killed {
    Killed(
        vlca(p, &[&["sim"], args].concat())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    )
}

/// Waits until `vlca scan` over `map` finds `expect` nodes (the simulator is up).
fn wait_for_nodes(p: &str, map: &[String], expect: usize) {
    for _ in 0..40 {
        let out = run(
            p,
            &[map, &["scan".into(), "--json".into()]].concat(),
            20,
            "vlca scan",
        );
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            if v["nodes"].as_array().map(Vec::len) == Some(expect) {
                return;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("the simulator's {expect} nodes never all answered");
}

/// The largest `force_n` of a recorded snapshot topic.
fn peak_force(file: &Path, topic: &str) -> f64 {
    read_topic(file, topic, OnCorrupt::Refuse)
        .unwrap()
        .value
        .iter()
        .filter_map(|(_, v)| v["force_n"].as_f64())
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn stream_on_three_buses_drives_a_node_on_each_and_each_follows() {
    let _turn = realtime();
    let p = prefix("mb-stream");
    let dir = tmpdir("stream");
    let file = dir.join("three.mcap");
    let _ = std::fs::remove_file(&file);
    // Two actuators per bus at half real time keep the test light on a shared 2-core machine
    // (the firmware's 50 ms watchdog is then 100 ms of wall time, and the stream tolerates
    // 1 s of silence): it checks the map, not the timing, which the benchmark
    // (host/benches/multibus_bench.rs) measures.
    let _sim = sim(
        &p,
        &[
            "--buses",
            "3",
            "--nodes",
            "2",
            "--duration",
            "30",
            "--speed",
            "0.5",
        ],
    );
    let map = bus_args(3);
    wait_for_nodes(&p, &map, 6);
    // One node per bus, a different id on each, so a frame on the wrong bus or node shows.
    let args: Vec<String> = [
        map.clone(),
        [
            "stream",
            "--node",
            "bus1/1,bus2/2,bus3/2",
            "--mode",
            "force",
            "--wave",
            "step:200:0.1",
            "--duration",
            "1.5",
            "--telemetry-timeout",
            "1",
            "--record",
            file.to_str().unwrap(),
            "--json",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
    ]
    .concat();
    let v = ok_json(&run(&p, &args, 60, "vlca stream"), "vlca stream");
    assert_eq!(v["pacing"]["cycles"], 1500, "{v}");
    assert_eq!(v["faults"].as_array().map(Vec::len), Some(0), "{v}");
    let buses = v["buses"].as_array().expect("per-bus counts");
    assert_eq!(buses.len(), 3, "{v}");
    for b in buses {
        // Every bus got its setpoints (one per cycle, plus enables and disables) and telemetry
        // of its two nodes (500 frames/s each at half real time).
        assert!(b["frames_tx"].as_u64().unwrap() >= 1500, "{b}");
        assert!(b["frames_rx"].as_u64().unwrap() > 1200, "{b}");
    }
    let nodes: Vec<(String, u64)> = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            (
                n["bus"].as_str().unwrap().to_string(),
                n["node"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        nodes,
        [("bus1".into(), 1), ("bus2".into(), 2), ("bus3".into(), 2)]
    );
    // Each driven node followed the 200 N step; a node on the same bus that was not driven did
    // not move.
    for (bus, node) in [("bus1", 1), ("bus2", 2), ("bus3", 2)] {
        let topic = format!("/vlca/{bus}/node{node}/TelemetrySnapshot");
        let peak = peak_force(&file, &topic);
        assert!(peak > 170.0, "{topic}: peak force {peak} N");
    }
    for (bus, node) in [("bus1", 2), ("bus2", 1), ("bus3", 1)] {
        let topic = format!("/vlca/{bus}/node{node}/TelemetrySnapshot");
        let peak = peak_force(&file, &topic);
        assert!(peak < 30.0, "{topic} moved although not driven: {peak} N");
    }
    let info = inspect(&file, OnCorrupt::Refuse).unwrap();
    for bus in ["bus1", "bus2", "bus3"] {
        let sp = info
            .topics
            .keys()
            .filter(|t| t.starts_with(&format!("/vlca/{bus}/")) && t.ends_with("/ForceSetpointFd"))
            .count();
        assert_eq!(sp, 1, "one driven node on {bus}: {:?}", info.topics.keys());
    }
}

const ROBOT: &str = r#"
[buses]
left = "iceoryx2:left"
right = "iceoryx2:right"

[joints.left_hip]
bus = "left"
node = 1

[joints.left_knee]
bus = "left"
node = 2
moment_arm = [[-1.0, 0.030], [1.0, 0.034]]

[joints.right_hip]
bus = "right"
node = 1
moment_arm = [[-1.0, 0.05], [1.0, 0.05]]
"#;

#[test]
fn record_on_two_buses_names_them_in_the_topics() {
    let _turn = realtime();
    let p = prefix("mb-record");
    let dir = tmpdir("record");
    let robot = dir.join("robot.toml");
    std::fs::write(&robot, ROBOT).unwrap();
    let file = dir.join("two.mcap");
    let _ = std::fs::remove_file(&file);
    let r = robot.to_str().unwrap();
    // The robot file says which simulated actuators each bus has: left 1 and 2, right 1.
    let _sim = sim(&p, &["--robot", r, "--duration", "30", "--speed", "0.5"]);
    let map: Vec<String> = vec!["--robot".into(), r.into()];
    wait_for_nodes(&p, &map, 3);
    let rec = vlca(
        &p,
        &[
            "--robot",
            r,
            "record",
            "--out",
            file.to_str().unwrap(),
            "--duration",
            "2.5",
            "--json",
        ],
    )
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(600));
    // A joint by name: the right bus's node 1, not the left's.
    let stream: Vec<String> = [
        "--robot",
        r,
        "stream",
        "--node",
        "right_hip",
        "--wave",
        "step:150:0",
        "--duration",
        "1",
        "--telemetry-timeout",
        "1",
        "--json",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let v = ok_json(&run(&p, &stream, 60, "vlca stream"), "vlca stream");
    assert_eq!(v["nodes"][0]["joint"], "right_hip", "{v}");
    assert_eq!(v["nodes"][0]["bus"], "right", "{v}");
    // Its effort from the robot file's moment arm: the elastomer force times 0.05 m.
    let (f, tq) = (
        v["nodes"][0]["force_n"].as_f64().unwrap(),
        v["nodes"][0]["torque_nm"].as_f64().expect("torque_nm"),
    );
    assert!((tq - 0.05 * f).abs() < 1e-6, "{v}");
    let v = ok_json(
        &wait_output(rec, Duration::from_secs(30), "vlca record"),
        "vlca record",
    );
    assert_eq!(v["frames_lost"], 0, "{v}");
    let info = inspect(&file, OnCorrupt::Refuse).unwrap();
    assert_eq!(info.damage, None);
    let t = &info.topics;
    for topic in [
        "/vlca/left/frames",
        "/vlca/right/frames",
        "/vlca/left/node1/Telemetry",
        "/vlca/left/node2/Telemetry",
        "/vlca/right/node1/Telemetry",
        "/vlca/left/node2/TelemetrySnapshot",
        "/vlca/right/node1/TelemetrySnapshot",
    ] {
        assert!(t.get(topic).copied().unwrap_or(0) > 500, "{topic}: {t:?}");
    }
    // Every topic carries a bus name: none of the one-bus layout, and no node 2 on the right.
    assert!(
        t.keys()
            .all(|k| k.starts_with("/vlca/left/") || k.starts_with("/vlca/right/")),
        "{t:?}"
    );
    assert!(!t.contains_key("/vlca/right/node2/Telemetry"), "{t:?}");
    // The setpoints went to the right bus only, one per cycle (in their CAN FD form: the
    // virtual buses run FD).
    assert_eq!(
        t.get("/vlca/right/node1/ForceSetpointFd").copied(),
        Some(1000),
        "{t:?}"
    );
    assert!(!t.contains_key("/vlca/left/node1/ForceSetpointFd"), "{t:?}");
    let peak = peak_force(&file, "/vlca/right/node1/TelemetrySnapshot");
    assert!(peak > 120.0, "right_hip did not follow: {peak} N");
    let left = peak_force(&file, "/vlca/left/node1/TelemetrySnapshot");
    assert!(left < 30.0, "left_hip moved: {left} N");
    // A replay needs to know which bus of the recording to send.
    let f = file.to_str().unwrap().to_string();
    let out = run(&p, &["replay".into(), f.clone()], 20, "vlca replay");
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("left, right") && err.contains("--from-bus"),
        "{err}"
    );
    let replay: Vec<String> = [
        "--bus",
        "iceoryx2:replayed",
        "replay",
        &f,
        "--from-bus",
        "right",
        "--speed",
        "20",
        "--json",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let v = ok_json(&run(&p, &replay, 30, "vlca replay"), "vlca replay");
    // The stream's frames on the right bus: its version query, 1000 setpoints, enable, disable.
    let sent = v["frames_sent"].as_u64().unwrap();
    assert!((1003..1010).contains(&sent), "{v}");
}

#[test]
fn an_estop_over_the_map_reaches_every_bus() {
    let _turn = realtime();
    let p = prefix("mb-estop");
    let _sim = sim(&p, &["--buses", "3", "--nodes", "2", "--duration", "30"]);
    let map = bus_args(3);
    wait_for_nodes(&p, &map, 6);
    // The monitor's table covers every bus, each row naming its bus.
    let monitor: Vec<String> = [
        map.clone(),
        [
            "monitor",
            "--format",
            "table",
            "--duration",
            "1.2",
            "--json",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
    ]
    .concat();
    let out = run(&p, &monitor, 30, "vlca monitor");
    assert!(out.status.success(), "{out:?}");
    let mut rows: Vec<(String, u64)> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .map(|v| {
            (
                v["bus"].as_str().unwrap_or("").to_string(),
                v["node"].as_u64().unwrap_or(0),
            )
        })
        .collect();
    rows.sort();
    rows.dedup();
    let want: Vec<(String, u64)> = (1..=3)
        .flat_map(|b| (1..=2).map(move |n| (format!("bus{b}"), n)))
        .collect();
    assert_eq!(rows, want);
    let enable: Vec<String> = [
        map.clone(),
        vec![
            "enable".into(),
            "--node".into(),
            "bus1/1,bus2/2,bus3/1".into(),
            "--json".into(),
        ],
    ]
    .concat();
    let v = ok_json(&run(&p, &enable, 30, "vlca enable"), "vlca enable");
    assert!(
        v.as_array()
            .unwrap()
            .iter()
            .all(|n| n["state"] == "enabled"),
        "{v}"
    );
    let estop: Vec<String> = [map.clone(), vec!["estop".into(), "--json".into()]].concat();
    let v = ok_json(&run(&p, &estop, 30, "vlca estop"), "vlca estop");
    assert_eq!(v["estop"], "sent", "{v}");
    let buses = v["buses"].as_array().unwrap();
    assert_eq!(buses.len(), 3, "{v}");
    for b in buses {
        assert_eq!(b["estop"], "sent", "{b}");
        assert_eq!(
            b["lane_listeners"], 1,
            "the simulator listens on every lane: {b}"
        );
    }
    // Every node of every bus latched the emergency stop, the enabled ones and the others.
    std::thread::sleep(Duration::from_millis(100));
    let all = "bus1/1,bus1/2,bus2/1,bus2/2,bus3/1,bus3/2";
    let disable: Vec<String> = [
        map.clone(),
        vec![
            "disable".into(),
            "--node".into(),
            all.into(),
            "--json".into(),
        ],
    ]
    .concat();
    let v = ok_json(&run(&p, &disable, 30, "vlca disable"), "vlca disable");
    let nodes = v.as_array().unwrap();
    assert_eq!(nodes.len(), 6, "{v}");
    for n in nodes {
        assert_eq!(n["state"], "fault", "{n}");
        assert_eq!(n["fault"], "emergency_stop", "{n}");
    }
}

#[test]
fn bad_robot_files_and_addresses_are_usage_errors() {
    let p = prefix("mb-bad");
    let dir = tmpdir("bad");
    let cases = [
        ("missing", None, "cannot read"),
        ("toml", Some("[buses\n"), "TOML"),
        (
            "unknown-bus",
            Some("[buses]\na = \"iceoryx2:a\"\n[joints.j]\nbus = \"b\"\nnode = 1\n"),
            "unknown bus `b`",
        ),
        (
            "duplicate-joint",
            Some("[buses]\na = \"iceoryx2:a\"\n[joints.j]\nbus = \"a\"\nnode = 1\n[joints.j]\nbus = \"a\"\nnode = 2\n"),
            "duplicate",
        ),
        (
            "duplicate-node",
            Some("[buses]\na = \"iceoryx2:a\"\n[joints.j]\nbus = \"a\"\nnode = 1\n[joints.k]\nbus = \"a\"\nnode = 1\n"),
            "both node 1",
        ),
    ];
    for (tag, text, says) in cases {
        let path = dir.join(format!("{tag}.toml"));
        let _ = std::fs::remove_file(&path);
        if let Some(t) = text {
            std::fs::write(&path, t).unwrap();
        }
        let args: Vec<String> = vec![
            "--robot".into(),
            path.to_str().unwrap().into(),
            "scan".into(),
            "--json".into(),
        ];
        let out = run(&p, &args, 20, "vlca scan");
        assert_eq!(out.status.code(), Some(2), "{tag}: {out:?}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["error"]["kind"], "usage", "{tag}: {v}");
        let msg = v["error"]["message"].as_str().unwrap();
        assert!(msg.contains(says) && msg.contains(tag), "{tag}: {msg}");
    }
    // A bare node id is ambiguous on several buses; an unknown bus is named.
    for (node, says) in [("2", "bus1/2, bus2/2"), ("bus9/1", "unknown bus `bus9`")] {
        let args: Vec<String> = [
            bus_args(2),
            vec!["enable".into(), "--node".into(), node.into()],
        ]
        .concat();
        let out = run(&p, &args, 20, "vlca enable");
        assert_eq!(out.status.code(), Some(2), "{node}: {out:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{node}: {err}");
    }
}
