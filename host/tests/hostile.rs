//! The host under hostile conditions, as processes (docs/reliability.md, "Host and tools"):
//! a flood of low-priority frames and a full virtual bus against an emergency stop, a simulator
//! killed under a stream, a faulted node, back-to-back and competing streams, SIGTERM, SIGHUP
//! and a double SIGINT, and a parameter save while enabled. Every test fails on the behaviour
//! the reliability review found (stated with each).

mod common;

use std::process::Stdio;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

use common::{realtime, signal, vlca, wait_output, Killed};
use vlca_host::session::Session;
use vlca_host::transport::iceoryx::IceoryxBus;
use vlca_host::transport::Transport;
use vlca_protocol::{CanFrame, FaultCode, NodeId, NodeState};

/// One bus prefix for the whole test binary, set before any bus is opened here, so that the
/// in-process participants and the `vlca` children meet; each test has its own bus name.
fn prefix() -> &'static str {
    static PREFIX: OnceLock<String> = OnceLock::new();
    PREFIX.get_or_init(|| {
        let p = common::prefix("hostile");
        // Before any test opens a bus: they all pass through here first.
        std::env::set_var(vlca_host::transport::iceoryx::PREFIX_ENV, &p);
        p
    })
}

fn n1() -> NodeId {
    NodeId::actuator(1).unwrap()
}

/// `vlca sim --model actuator` on bus `name`.
fn sim(name: &str) -> Killed {
    let bus = format!("iceoryx2:{name}");
    Killed(
        vlca(prefix(), &["--bus", &bus, "sim", "--model", "actuator"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

/// `vlca --bus iceoryx2:NAME ARGS`.
fn on(name: &str, args: &[&str]) -> std::process::Command {
    let bus = format!("iceoryx2:{name}");
    let mut all = vec!["--bus", bus.as_str()];
    all.extend_from_slice(args);
    let mut c = vlca(prefix(), &all);
    c.stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

/// A session on bus `name` that has seen node 1's telemetry.
fn observer(name: &str) -> Session {
    let mut s = Session::new(Box::new(IceoryxBus::open(name).unwrap()), None);
    s.wait_for_telemetry(&[n1()], Duration::from_secs(10))
        .expect("the simulator did not come up");
    s
}

/// Watches node 1 for `d`; returns every (time since start, state, fault) change seen.
fn watch(s: &mut Session, d: Duration) -> Vec<(Duration, NodeState, FaultCode)> {
    let start = Instant::now();
    let mut seen: Vec<(Duration, NodeState, FaultCode)> = Vec::new();
    while start.elapsed() < d {
        s.poll().unwrap();
        if let Some(st) = s.state_of(n1()) {
            if seen
                .last()
                .is_none_or(|l| (l.1, l.2) != (st.state, st.fault))
            {
                seen.push((start.elapsed(), st.state, st.fault));
            }
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    seen
}

fn code(out: &std::process::Output) -> i32 {
    out.status.code().unwrap_or(-1)
}

fn text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

fn rss_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

fn unique(tag: &str) -> String {
    format!(
        "{tag}-{:x}",
        Instant::now().elapsed().subsec_nanos() ^ std::process::id()
    )
}

/// Review finding: a flood of id-0x7FF frames delayed a Disable and an estop by about 21 s and
/// grew the simulator's memory without bound; with every participant slot taken, `vlca estop`
/// failed with exit 3.
#[test]
fn an_estop_gets_through_a_flood_and_a_full_bus() {
    let _t = realtime();
    let name = unique("flood");
    let mut sim = sim(&name);
    let mut obs = observer(&name);
    let rss0 = rss_kb(sim.0.id());
    let stop = Arc::new(AtomicBool::new(false));
    let flooder = {
        let (stop, name) = (stop.clone(), name.clone());
        std::thread::spawn(move || {
            let mut b = IceoryxBus::open(&name).unwrap();
            let f = CanFrame::from_parts(0x7FF, &[0x55; 8], false).unwrap();
            let mut n = 0u64;
            while !stop.load(Ordering::Relaxed) {
                if b.send(&f).is_ok() {
                    n += 1;
                }
            }
            n
        })
    };
    // Take every participant slot that is left.
    let mut extra = Vec::new();
    while let Ok(b) = IceoryxBus::open(&name) {
        extra.push(b);
        assert!(
            extra.len() < 64,
            "the bus admits more participants than it says"
        );
    }
    assert!(
        IceoryxBus::open(&name).is_err(),
        "the bus must be full for this test to mean anything"
    );
    // Let the flood run, keeping the observer drained.
    let _ = watch(&mut obs, Duration::from_millis(1000));
    let t = Instant::now();
    let out = on(&name, &["estop"]).output().unwrap();
    let estop_took = t.elapsed();
    assert_eq!(code(&out), 0, "{}", text(&out));
    assert!(text(&out).contains("emergency lane: 1"), "{}", text(&out));
    let seen = watch(&mut obs, Duration::from_millis(1000));
    let faulted = seen
        .iter()
        .find(|(_, st, f)| *st == NodeState::Fault && *f == FaultCode::EmergencyStop)
        .map(|(at, ..)| *at)
        .unwrap_or_else(|| panic!("no emergency stop within 1 s of `vlca estop`: {seen:?}"));
    let rss1 = rss_kb(sim.0.id());
    stop.store(true, Ordering::Relaxed);
    let flooded = flooder.join().unwrap();
    drop(extra);
    signal(&sim.0, "TERM");
    let child = std::mem::replace(
        &mut sim.0,
        std::process::Command::new("true").spawn().unwrap(),
    );
    let out = wait_output(child, Duration::from_secs(5), "vlca sim");
    let served = String::from_utf8_lossy(&out.stderr).to_string();
    println!(
        "flood of {flooded} frames; estop: `vlca estop` ran {:.1} ms, the fault was seen {:.1} ms \
         after it returned; simulator RSS {} -> {} kB; {}",
        estop_took.as_secs_f64() * 1e3,
        faulted.as_secs_f64() * 1e3,
        rss0,
        rss1,
        served.lines().last().unwrap_or("")
    );
    assert!(
        flooded > 100_000,
        "the flood was not a flood: {flooded} frames"
    );
    assert!(
        faulted < Duration::from_millis(300),
        "the estop took {faulted:?} after `vlca estop` returned: {seen:?}"
    );
    assert!(
        rss1 < rss0 + 40_000,
        "the simulator's memory grew under the flood: {rss0} -> {rss1} kB"
    );
    let dropped: u64 = served
        .split(" dropped")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no drop count in: {served}"));
    assert!(
        dropped > 0,
        "a flood that outruns the bus must be dropped and counted"
    );
}

/// Review finding: with the simulator killed mid-stream, `stream` ran to its end and exited 0
/// with "n1: enabled".
#[test]
fn stream_fails_when_its_simulator_dies() {
    let _t = realtime();
    let name = unique("killed");
    let mut sim = sim(&name);
    let _ = observer(&name);
    let stream = on(&name, &["stream", "--duration", "5"]).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(800));
    let killed = Instant::now();
    sim.0.kill().unwrap();
    let out = wait_output(stream, Duration::from_secs(3), "vlca stream");
    let after = killed.elapsed();
    assert_eq!(code(&out), 8, "{}", text(&out));
    assert!(text(&out).contains("went silent"), "{}", text(&out));
    assert!(
        after < Duration::from_millis(1000),
        "noticed only after {after:?}"
    );
}

/// Review finding: after an estop, `stream` and `enable` exited 0 with the node in fault.
#[test]
fn a_faulted_node_is_never_reported_enabled() {
    let _t = realtime();
    let name = unique("faulted");
    let _sim = sim(&name);
    let _ = observer(&name);
    assert_eq!(code(&on(&name, &["estop"]).output().unwrap()), 0);
    std::thread::sleep(Duration::from_millis(50));
    let out = on(&name, &["enable"]).output().unwrap();
    assert_eq!(code(&out), 9, "{}", text(&out));
    assert!(text(&out).contains("emergency_stop"), "{}", text(&out));
    let out = on(&name, &["stream", "--duration", "0.3"])
        .output()
        .unwrap();
    assert_eq!(code(&out), 9, "{}", text(&out));
    let out = on(&name, &["clear"]).output().unwrap();
    assert_eq!(code(&out), 0, "{}", text(&out));
    let out = on(&name, &["stream", "--duration", "0.3"])
        .output()
        .unwrap();
    assert_eq!(code(&out), 0, "{}", text(&out));
}

/// Review finding: a stream started right after another found the node still stopping, lost
/// its enable, streamed to a disabled node and exited 0.
#[test]
fn back_to_back_streams_both_drive_the_node() {
    let _t = realtime();
    let name = unique("b2b");
    let _sim = sim(&name);
    let mut obs = observer(&name);
    let out = on(&name, &["stream", "--duration", "0.3"])
        .output()
        .unwrap();
    assert_eq!(code(&out), 0, "{}", text(&out));
    let second = on(&name, &["stream", "--duration", "0.6"]).spawn().unwrap();
    let seen = watch(&mut obs, Duration::from_millis(900));
    let out = wait_output(second, Duration::from_secs(3), "second stream");
    assert_eq!(code(&out), 0, "{}", text(&out));
    // The first stream's disable leaves the node stopping; the second must enable it again.
    let stopping = seen.iter().position(|s| s.1 == NodeState::Stopping);
    let enabled_after = stopping
        .and_then(|i| seen.get(i..))
        .is_some_and(|rest| rest.iter().any(|s| s.1 == NodeState::Enabled));
    assert!(
        enabled_after,
        "the second stream never enabled the node: {seen:?}"
    );
}

/// Review finding: a second host streaming to the same node was neither refused nor warned.
#[test]
fn a_second_host_on_the_same_node_is_refused() {
    let _t = realtime();
    let name = unique("second");
    let _sim = sim(&name);
    let _ = observer(&name);
    let first = on(&name, &["stream", "--duration", "2"]).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(700));
    let out = on(&name, &["stream", "--duration", "0.3"])
        .output()
        .unwrap();
    assert_eq!(code(&out), 7, "{}", text(&out));
    assert!(text(&out).contains("another host"), "{}", text(&out));
    let out = wait_output(first, Duration::from_secs(4), "first stream");
    assert_eq!(
        code(&out),
        0,
        "the refused one must not disturb the first: {}",
        text(&out)
    );
}

/// Streams, sends `signals` to the stream after 0.6 s, and returns the stream's exit code and
/// what the node did in the second after.
fn stream_then_signal(tag: &str, signals: &[&str]) -> (i32, Vec<(Duration, NodeState, FaultCode)>) {
    let name = unique(tag);
    let _sim = sim(&name);
    let mut obs = observer(&name);
    let stream = on(&name, &["stream", "--duration", "5"]).spawn().unwrap();
    let _ = watch(&mut obs, Duration::from_millis(600));
    for s in signals {
        signal(&stream, s);
    }
    let seen = watch(&mut obs, Duration::from_millis(1000));
    let out = wait_output(stream, Duration::from_secs(3), "vlca stream");
    (code(&out), seen)
}

/// After a safe stop the node is disabled by the host's Disable, which leaves no fault; a host
/// that died without one leaves the watchdog's `command_timeout`.
fn assert_disabled_by_the_host(what: &str, rc: i32, seen: &[(Duration, NodeState, FaultCode)]) {
    assert_eq!(rc, 130, "{what}: exit code");
    assert!(
        seen.iter()
            .any(|s| s.1 == NodeState::Disabled || s.1 == NodeState::Ready),
        "{what}: the node never stopped: {seen:?}"
    );
    assert!(
        seen.iter().all(|s| s.2 == FaultCode::None),
        "{what}: the node stopped on its watchdog, not on a Disable: {seen:?}"
    );
}

/// Review finding: SIGTERM and SIGHUP skipped the safe stop (no Disable was sent).
#[test]
fn sigterm_and_sighup_disable_the_nodes() {
    let _t = realtime();
    for sig in ["TERM", "HUP"] {
        let (rc, seen) = stream_then_signal(&format!("sig{sig}"), &[sig]);
        assert_disabled_by_the_host(sig, rc, &seen);
    }
}

/// Review finding: a double SIGINT within 5 ms quit at once, without the Disable.
#[test]
fn a_double_sigint_still_disables_the_nodes() {
    let _t = realtime();
    let (rc, seen) = stream_then_signal("int2", &["INT", "INT"]);
    assert_disabled_by_the_host("double SIGINT", rc, &seen);
}

/// Review finding: `sysid` restored its watchdog before the node had stopped, failed with
/// exit 6, and SIGTERM left the watchdog at 0.25 s.
#[test]
fn an_interrupted_sysid_restores_the_watchdog() {
    let _t = realtime();
    let name = unique("sysid");
    let _sim = sim(&name);
    let _ = observer(&name);
    let before = on(&name, &["param", "get", "watchdog_timeout_s"])
        .output()
        .unwrap();
    assert_eq!(code(&before), 0, "{}", text(&before));
    let dir = std::env::temp_dir().join(format!("vlca-hostile-sysid-{}", std::process::id()));
    let sysid = on(
        &name,
        &["sysid", "--duration", "4", "--out", dir.to_str().unwrap()],
    )
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    signal(&sysid, "TERM");
    let out = wait_output(sysid, Duration::from_secs(5), "vlca sysid");
    assert_eq!(code(&out), 130, "{}", text(&out));
    let after = on(&name, &["param", "get", "watchdog_timeout_s"])
        .output()
        .unwrap();
    assert_eq!(code(&after), 0, "{}", text(&after));
    assert_eq!(
        String::from_utf8_lossy(&before.stdout),
        String::from_utf8_lossy(&after.stdout),
        "the watchdog was not restored"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// Review finding: `param save` while enabled was accepted, against docs/protocol.md.
#[test]
fn a_save_while_enabled_is_refused() {
    let _t = realtime();
    let name = unique("save");
    let _sim = sim(&name);
    let mut obs = observer(&name);
    let stream = on(&name, &["stream", "--duration", "1.5"]).spawn().unwrap();
    let seen = watch(&mut obs, Duration::from_millis(500));
    assert!(seen.iter().any(|s| s.1 == NodeState::Enabled), "{seen:?}");
    let out = on(&name, &["param", "save"]).output().unwrap();
    assert_eq!(code(&out), 6, "{}", text(&out));
    assert!(text(&out).contains("not_while_enabled"), "{}", text(&out));
    let _ = wait_output(stream, Duration::from_secs(4), "vlca stream");
    // Once the stop ramp is over, the save goes through.
    let seen = watch(&mut obs, Duration::from_millis(400));
    assert!(
        seen.last()
            .is_some_and(|s| matches!(s.1, NodeState::Disabled | NodeState::Ready)),
        "{seen:?}"
    );
    let out = on(&name, &["param", "save"]).output().unwrap();
    assert_eq!(code(&out), 0, "{}", text(&out));
}

/// Review finding: `sysid` exited 0 on a 38 % fit, and said nothing about it.
#[test]
fn a_sysid_fit_worse_than_accepted_is_reported_and_fails() {
    let _t = realtime();
    let name = unique("fit");
    let _sim = sim(&name);
    let _ = observer(&name);
    let dir = std::env::temp_dir().join(format!("vlca-hostile-fit-{}", std::process::id()));
    // No real fit is this good: the threshold stands in for a poor fit.
    let out = on(
        &name,
        &[
            "sysid",
            "--duration",
            "2",
            "--max-fit-error",
            "0.001",
            "--out",
            dir.to_str().unwrap(),
        ],
    )
    .output()
    .unwrap();
    assert_eq!(code(&out), 7, "{}", text(&out));
    assert!(text(&out).contains("do not trust"), "{}", text(&out));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sysid.json")).unwrap()).unwrap();
    assert_eq!(report["fit_acceptable"], false);
    assert!(report["fit_quality"].is_string());
    let _ = std::fs::remove_dir_all(dir);
}

/// Review finding: SIGINT during `replay` left the replayed nodes enabled (no Disable).
#[test]
fn an_interrupted_replay_disables_the_nodes_it_enabled() {
    let _t = realtime();
    let name = unique("replay");
    let _sim = sim(&name);
    let mut obs = observer(&name);
    let dir = std::env::temp_dir().join(format!("vlca-hostile-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("stream.mcap");
    let f = file.to_str().unwrap();
    let out = on(&name, &["stream", "--duration", "3", "--record", f])
        .output()
        .unwrap();
    assert_eq!(code(&out), 0, "{}", text(&out));
    // A second recording to the same file is refused, unless asked.
    let out = on(&name, &["stream", "--duration", "0.1", "--record", f])
        .output()
        .unwrap();
    assert_eq!(code(&out), 4, "{}", text(&out));
    let _ = watch(&mut obs, Duration::from_millis(400));
    let replay = on(&name, &["replay", f]).spawn().unwrap();
    let seen = watch(&mut obs, Duration::from_millis(800));
    assert!(
        seen.iter().any(|s| s.1 == NodeState::Enabled),
        "the replay never drove the node: {seen:?}"
    );
    signal(&replay, "INT");
    let seen = watch(&mut obs, Duration::from_millis(1000));
    let out = wait_output(replay, Duration::from_secs(3), "vlca replay");
    assert_disabled_by_the_host("replay", code(&out), &seen);
    // Review finding: `replay --all` sent the node's own frames to the live node, which faulted
    // with `duplicate_node_id`, and exited 0.
    let out = on(&name, &["replay", "--all", f]).output().unwrap();
    assert_eq!(code(&out), 7, "{}", text(&out));
    assert!(text(&out).contains("duplicate_node_id"), "{}", text(&out));
    let seen = watch(&mut obs, Duration::from_millis(300));
    assert!(
        seen.iter().all(|s| s.2 != FaultCode::DuplicateNodeId),
        "the refused replay still faulted the node: {seen:?}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
