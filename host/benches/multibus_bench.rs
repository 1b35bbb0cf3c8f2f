//! Several buses from one host, against one bus, in the same run
//! (`cargo bench -p vlca-host --bench multibus_bench`):
//! - run A: one simulated bus with four actuators; run B: three buses of four (12 actuators);
//! - every cycle (1 kHz, 5000 cycles) sends a force setpoint to every actuator of every bus
//!   through the host's one I/O thread per bus ([`ThreadedBus`]), as `vlca stream` does;
//! - per bus: the cycle jitter (when the bus's thread sent the cycle's first frame, behind the
//!   cycle's deadline) and the command-to-telemetry latency (from that send to the receipt
//!   stamp of the node's answer), p50 and p99; then the ratio of run B's worst bus to run A.
//!
//! The buses are served by one echo process (this executable, started with
//! `VLCA_MULTIBUS_ECHO`), one thread polling every bus of the run, that answers every setpoint
//! with a telemetry frame of the addressed node. The firmware simulator sends telemetry on its
//! own 1 kHz clock, whatever the command, so against it the latency would measure the phase
//! between two clocks; the echo measures what the host's threads and the transport add, and
//! one echo thread for one bus or three keeps the other side's load on the cores alike in both
//! runs. Goal: run B's p99s within 2x of run A's.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use vlca_host::multibus::ThreadedBus;
use vlca_host::session::quantile;
use vlca_host::transport::iceoryx::IceoryxBus;
use vlca_host::transport::Transport;
use vlca_protocol::{decode, encode, Message, NodeId, Telemetry, TelemetrySnapshot};

const ECHO_ENV: &str = "VLCA_MULTIBUS_ECHO";
/// Actuators per bus: what classic CAN carries at 1 kHz (docs/protocol.md).
const NODES: u8 = 4;
const CYCLES: usize = 5000;
const PERIOD: Duration = Duration::from_millis(1);

/// The echo nodes of every bus of a run, in one thread: answers each setpoint to node
/// 1..=NODES with that node's telemetry frame on the same bus, polling the buses in turn,
/// spinning briefly after a frame and sleeping between cycles (as a served simulator does
/// between its slices), until `secs` pass. One thread for one bus or three, so that runs A and
/// B load the machine's cores alike apart from the host's own threads.
fn echo(bus_names: &str, secs: f64) {
    let mut buses = Vec::new();
    for name in bus_names.split(',') {
        match IceoryxBus::open(name) {
            Ok(b) => buses.push(b),
            Err(_) => return,
        }
    }
    let replies: Vec<_> = (1..=NODES)
        .filter_map(|n| {
            let node = NodeId::actuator(n)?;
            let t = Telemetry::from_snapshot(&TelemetrySnapshot::default(), 0);
            encode(node, &Message::Telemetry(t), false).ok()
        })
        .collect();
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut active = Instant::now();
    while Instant::now() < end {
        let mut got = false;
        for bus in buses.iter_mut() {
            match bus.try_recv() {
                Ok(Some(f)) => {
                    got = true;
                    if let Ok((n, Message::ForceSetpoint { .. })) = decode(&f) {
                        if let Some(r) = replies.get(usize::from(n.raw()).wrapping_sub(1)) {
                            let _ = bus.send(r);
                        }
                    }
                }
                Ok(None) => {}
                Err(_) => return,
            }
        }
        if got {
            active = Instant::now();
        } else if active.elapsed() < Duration::from_micros(200) {
            std::hint::spin_loop();
        } else {
            std::thread::sleep(Duration::from_micros(50));
        }
    }
}

/// What one bus of a run measured.
struct BusResult {
    jitter_us: Vec<f64>,
    latency_us: Vec<f64>,
    first_sends: Vec<Instant>,
    replies: usize,
}

/// Runs `buses` buses of NODES echo nodes for CYCLES cycles; per bus, and the host cycle's own
/// lateness.
fn run(tag: &str, buses: usize) -> Option<(Vec<BusResult>, Vec<f64>)> {
    let exe = std::env::current_exe().ok()?;
    let names: Vec<String> = (0..buses)
        .map(|b| format!("mbb-{}-{tag}-{b}", std::process::id()))
        .collect();
    let secs = CYCLES as f64 * PERIOD.as_secs_f64() + 10.0;
    let mut children: Vec<Child> = Command::new(&exe)
        .env(ECHO_ENV, names.join(","))
        .env("VLCA_MULTIBUS_SECS", secs.to_string())
        .stdout(Stdio::null())
        .spawn()
        .ok()
        .into_iter()
        .collect();
    let setpoint = |n: u8| {
        NodeId::actuator(n).and_then(|node| {
            encode(
                node,
                &Message::ForceSetpoint {
                    force_n: 10.0,
                    ff_n: 0.0,
                },
                false,
            )
            .ok()
        })
    };
    let frames: Vec<_> = (1..=NODES).filter_map(setpoint).collect();
    // Each bus's echo attached (it answered) before its I/O thread starts.
    let mut threaded = Vec::new();
    for n in &names {
        let mut raw = IceoryxBus::open(n).ok()?;
        let start = Instant::now();
        loop {
            raw.send(&frames[0]).ok()?;
            if raw
                .recv_timeout(Duration::from_millis(10))
                .ok()
                .flatten()
                .is_some()
            {
                break;
            }
            if start.elapsed() > Duration::from_secs(5) {
                println!("{tag}: the echo node did not attach to {n}");
                return None;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
        while raw.try_recv().ok().flatten().is_some() {}
        threaded.push(ThreadedBus::spawn_logged(Box::new(raw), n).ok()?);
    }
    let mut replies: Vec<Vec<Vec<Instant>>> = vec![vec![Vec::new(); NODES as usize]; buses];
    let mut lateness = Vec::with_capacity(CYCLES);
    let mut dues = Vec::with_capacity(CYCLES);
    let take = |threaded: &mut Vec<ThreadedBus>, replies: &mut Vec<Vec<Vec<Instant>>>| {
        let mut got = 0;
        for (b, bus) in threaded.iter_mut().enumerate() {
            while let Ok(Some(f)) = bus.try_recv() {
                got += 1;
                if let (Ok((n, Message::Telemetry(_))), Some(at)) = (decode(&f), bus.rx_stamp()) {
                    if let Some(v) = replies[b].get_mut(usize::from(n.raw()).wrapping_sub(1)) {
                        v.push(at);
                    }
                }
            }
        }
        got
    };
    let start = Instant::now() + PERIOD;
    for k in 0..CYCLES {
        let due = start + PERIOD * k as u32;
        // The pacer of `vlca stream` (`MultiSession::run_paced`): receive, sleep, then spin.
        loop {
            let now = Instant::now();
            if now >= due {
                break;
            }
            if take(&mut threaded, &mut replies) > 0 {
                continue;
            }
            let left = due - now;
            if left > Duration::from_micros(200) {
                std::thread::sleep(
                    (left - Duration::from_micros(200)).min(Duration::from_micros(200)),
                );
            } else {
                std::hint::spin_loop();
            }
        }
        lateness.push(Instant::now().duration_since(due).as_secs_f64() * 1e6);
        dues.push(due);
        for bus in threaded.iter_mut() {
            for f in &frames {
                let _ = bus.send(f);
            }
        }
    }
    let end = Instant::now() + Duration::from_millis(100);
    while Instant::now() < end {
        take(&mut threaded, &mut replies);
        std::thread::sleep(Duration::from_micros(200));
    }
    let mut out = Vec::new();
    for (b, bus) in threaded.iter().enumerate() {
        let sends = bus.send_log();
        let per = NODES as usize;
        let mut jitter = Vec::with_capacity(CYCLES);
        let mut first_sends = Vec::with_capacity(CYCLES);
        for (k, due) in dues.iter().enumerate() {
            if let Some(t) = sends.get(k * per) {
                jitter.push(t.saturating_duration_since(*due).as_secs_f64() * 1e6);
                first_sends.push(*t);
            }
        }
        // The echo answers in order, so node n's i-th answer is to its i-th setpoint.
        let mut latency = Vec::new();
        let mut count = 0;
        for (n, stamps) in replies[b].iter().enumerate() {
            count += stamps.len();
            for (i, at) in stamps.iter().enumerate() {
                if let Some(sent) = sends.get(i * per + n) {
                    latency.push(at.saturating_duration_since(*sent).as_secs_f64() * 1e6);
                }
            }
        }
        out.push(BusResult {
            jitter_us: jitter,
            latency_us: latency,
            first_sends,
            replies: count,
        });
    }
    drop(threaded);
    for c in &mut children {
        let _ = c.kill();
        let _ = c.wait();
    }
    Some((out, lateness))
}

/// The 1-minute load average (Linux), for the figures' context: on a busy 2-core machine they
/// measure the scheduler.
fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

fn p(v: &[f64], q: f64) -> f64 {
    quantile(&mut v.to_vec(), q)
}

fn main() {
    if let Ok(name) = std::env::var(ECHO_ENV) {
        let secs = std::env::var("VLCA_MULTIBUS_SECS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(20.0);
        echo(&name, secs);
        return;
    }
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing and wants a quick exit.
    if !std::env::args().any(|a| a == "--bench") {
        println!("multibus bench: run with `cargo bench -p vlca-host --bench multibus_bench`");
        return;
    }
    println!(
        "multibus bench: {NODES} echo nodes per bus (one echo thread), a force setpoint to every node every cycle, \
         1 kHz, {CYCLES} cycles per run; load average {} before",
        load()
    );
    let Some((one, one_late)) = run("a", 1) else {
        println!("run A failed");
        return;
    };
    let Some((three, three_late)) = run("b", 3) else {
        println!("run B failed");
        return;
    };
    println!(
        "run                bus  jitter p50 / p99 us   command->telemetry p50 / p99 us   answers"
    );
    let row = |run: &str, b: usize, r: &BusResult| {
        println!(
            "{run:<18} {:>3}  {:>8.1} / {:>8.1}      {:>8.1} / {:>8.1}                {:>6} of {}",
            b + 1,
            p(&r.jitter_us, 0.5),
            p(&r.jitter_us, 0.99),
            p(&r.latency_us, 0.5),
            p(&r.latency_us, 0.99),
            r.replies,
            CYCLES * NODES as usize
        );
    };
    for (b, r) in one.iter().enumerate() {
        row("A: 1 bus x 4", b, r);
    }
    for (b, r) in three.iter().enumerate() {
        row("B: 3 buses x 4", b, r);
    }
    // How far apart the buses' threads sent one cycle's first frames.
    let skew: Vec<f64> = (0..CYCLES)
        .filter_map(|k| {
            let t: Vec<Instant> = three
                .iter()
                .filter_map(|r| r.first_sends.get(k).copied())
                .collect();
            let (lo, hi) = (t.iter().min()?, t.iter().max()?);
            Some(hi.duration_since(*lo).as_secs_f64() * 1e6)
        })
        .collect();
    println!(
        "host cycle lateness p50 / p99: A {:.1} / {:.1} us, B {:.1} / {:.1} us",
        p(&one_late, 0.5),
        p(&one_late, 0.99),
        p(&three_late, 0.5),
        p(&three_late, 0.99)
    );
    println!(
        "B: spread of one cycle's first sends across the 3 buses, p50 / p99: {:.1} / {:.1} us",
        p(&skew, 0.5),
        p(&skew, 0.99)
    );
    let worst = |f: fn(&BusResult) -> &Vec<f64>| {
        three
            .iter()
            .map(|r| p(f(r), 0.99))
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let base_j = p(&one[0].jitter_us, 0.99);
    let base_l = p(&one[0].latency_us, 0.99);
    let rj = worst(|r| &r.jitter_us) / base_j;
    let rl = worst(|r| &r.latency_us) / base_l;
    vlca_analysis::bench::report("a_jitter_p50_us", p(&one[0].jitter_us, 0.5));
    vlca_analysis::bench::report("a_jitter_p99_us", base_j);
    vlca_analysis::bench::report("a_latency_p50_us", p(&one[0].latency_us, 0.5));
    vlca_analysis::bench::report("a_latency_p99_us", base_l);
    vlca_analysis::bench::report("b_jitter_p99_worst_us", worst(|r| &r.jitter_us));
    vlca_analysis::bench::report("b_latency_p99_worst_us", worst(|r| &r.latency_us));
    vlca_analysis::bench::report("b_skew_p99_us", p(&skew, 0.99));
    vlca_analysis::bench::report("ratio_jitter_p99", rj);
    vlca_analysis::bench::report("ratio_latency_p99", rl);
    let answers: usize = one.iter().chain(three.iter()).map(|r| r.replies).sum();
    vlca_analysis::bench::report("answers", answers as f64);
    vlca_analysis::bench::report("answers_expected", (4 * CYCLES * NODES as usize) as f64);
    println!(
        "ratio of B's worst bus to A, p99: jitter {rj:.2}, command->telemetry {rl:.2} (goal <= 2: {})",
        if rj <= 2.0 && rl <= 2.0 { "met" } else { "not met" }
    );
    println!("load average {} after", load());
}
