//! Host benchmarks, printed in one run (`cargo bench -p vlca-host --bench host_bench`):
//! - the command period jitter of the 1 kHz paced loop (p50/p99);
//! - the command-to-telemetry round trip over the iceoryx2 bus to a node in another process
//!   that answers every command with a telemetry frame (p50/p99; goal p99 <= 100 us);
//! - frames/s through the python-can transport on the `virtual` interface, against iceoryx2.
//!
//! About 20 s in all. The echo node is this same executable, started with `VLCA_BENCH_ECHO`.

use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use vlca_host::session::{quantile, Session};
use vlca_host::transport::iceoryx::IceoryxBus;
use vlca_host::transport::Transport;
use vlca_protocol::{encode, Message, NodeId, Telemetry, TelemetrySnapshot};

const ECHO_ENV: &str = "VLCA_BENCH_ECHO";

fn node() -> NodeId {
    NodeId::actuator(1).unwrap_or(NodeId::BROADCAST)
}

/// The echo node: answers each frame with one telemetry frame, until `secs` pass.
fn echo(bus_name: &str, secs: f64) {
    let mut bus = IceoryxBus::open(bus_name).expect("echo bus");
    let reply = encode(
        node(),
        &Message::Telemetry(Telemetry::from_snapshot(&TelemetrySnapshot::default(), 0)),
        false,
    )
    .expect("telemetry frame");
    let end = Instant::now() + Duration::from_secs_f64(secs);
    while Instant::now() < end {
        match bus.try_recv() {
            Ok(Some(_)) => {
                let _ = bus.send(&reply);
            }
            Ok(None) => std::hint::spin_loop(),
            Err(_) => return,
        }
    }
}

fn jitter(bus_name: &str) {
    let bus = IceoryxBus::open(bus_name).expect("bus");
    let mut s = Session::new(Box::new(bus), None);
    let stop = AtomicBool::new(false);
    let frame_msg = Message::ForceSetpoint {
        force_n: 100.0,
        ff_n: 0.0,
    };
    let st = s
        .run_paced(
            Duration::from_millis(1),
            Duration::from_secs(5),
            &stop,
            |s, _, _| s.send(node(), &frame_msg),
        )
        .expect("paced loop");
    println!(
        "command period jitter at 1 kHz (5000 cycles): p50 {:.1} us, p99 {:.1} us, max {:.1} us",
        st.jitter_p50_us, st.jitter_p99_us, st.jitter_max_us
    );
    vlca_analysis::bench::report("jitter_p50_us", st.jitter_p50_us);
    vlca_analysis::bench::report("jitter_p99_us", st.jitter_p99_us);
}

fn round_trip(bus_name: &str) {
    let exe = std::env::current_exe().expect("exe");
    let mut child = Command::new(exe)
        .env(ECHO_ENV, bus_name)
        .stdout(Stdio::null())
        .spawn()
        .expect("echo process");
    let mut bus = IceoryxBus::open(bus_name).expect("bus");
    let cmd = encode(
        node(),
        &Message::ForceSetpoint {
            force_n: 10.0,
            ff_n: 0.0,
        },
        false,
    )
    .expect("frame");
    // Wait for the echo node to attach.
    let start = Instant::now();
    loop {
        bus.send(&cmd).expect("send");
        if bus
            .recv_timeout(Duration::from_millis(10))
            .ok()
            .flatten()
            .is_some()
        {
            break;
        }
        if start.elapsed() > Duration::from_secs(5) {
            println!("round trip: echo node did not attach");
            let _ = child.kill();
            let _ = child.wait();
            return;
        }
    }
    while bus.try_recv().ok().flatten().is_some() {}
    let mut rtt = Vec::new();
    let mut lost = 0;
    for _ in 0..5000 {
        let t0 = Instant::now();
        bus.send(&cmd).expect("send");
        match bus.recv_timeout(Duration::from_millis(50)) {
            Ok(Some(_)) => rtt.push(t0.elapsed().as_secs_f64() * 1e6),
            _ => lost += 1,
        }
        // Commands go out at 1 kHz in use; pace a little so the echo node is not saturated.
        let until = t0 + Duration::from_micros(200);
        while Instant::now() < until {
            std::hint::spin_loop();
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    let p50 = quantile(&mut rtt, 0.5);
    let p99 = quantile(&mut rtt, 0.99);
    vlca_analysis::bench::report("rtt_p50_us", p50);
    vlca_analysis::bench::report("rtt_p99_us", p99);
    vlca_analysis::bench::report("rtt_lost", f64::from(lost));
    println!(
        "command->telemetry round trip over iceoryx2, other process (5000): p50 {p50:.1} us, p99 {p99:.1} us (goal p99 <= 100 us){}",
        if lost > 0 { format!(", {lost} lost") } else { String::new() }
    );
}

fn throughput(a: &mut dyn Transport, b: &mut dyn Transport, n: usize) -> f64 {
    let frame = encode(
        node(),
        &Message::ForceSetpoint {
            force_n: 1.0,
            ff_n: 0.0,
        },
        false,
    )
    .expect("frame");
    let t0 = Instant::now();
    let mut got = 0;
    for _ in 0..n {
        a.send(&frame).expect("send");
        while let Ok(Some(_)) = b.try_recv() {
            got += 1;
        }
    }
    while got < n {
        match b.recv_timeout(Duration::from_millis(200)) {
            Ok(Some(_)) => got += 1,
            _ => break,
        }
    }
    got as f64 / t0.elapsed().as_secs_f64()
}

fn frames_per_second(bus_name: &str) {
    let mut a = IceoryxBus::open(bus_name).expect("bus a");
    let mut b = IceoryxBus::open(bus_name).expect("bus b");
    let ice = throughput(&mut a, &mut b, 100_000);
    println!("iceoryx2 transport: {ice:.0} frames/s (send + receive, one thread)");
    vlca_analysis::bench::report("iceoryx2_frames_per_s", ice);
    #[cfg(feature = "python")]
    {
        use vlca_host::transport::python_can::PythonCanBus;
        let ch = format!("{bus_name}-pycan");
        match (
            PythonCanBus::open("virtual", &ch),
            PythonCanBus::open("virtual", &ch),
        ) {
            (Ok(mut pa), Ok(mut pb)) => {
                let py = throughput(&mut pa, &mut pb, 20_000);
                vlca_analysis::bench::report("python_can_frames_per_s", py);
                println!(
                    "python-can transport (virtual interface): {py:.0} frames/s = {:.4} of iceoryx2 ({:.0}x slower)",
                    py / ice,
                    ice / py
                );
            }
            (Err(e), _) | (_, Err(e)) => println!("python-can: SKIPPED ({e})"),
        }
    }
}

fn main() {
    if let Ok(name) = std::env::var(ECHO_ENV) {
        echo(&name, 30.0);
        return;
    }
    // `cargo bench` passes `--bench`; nothing else is accepted.
    let name = format!("bench-{}", std::process::id());
    std::env::set_var(
        vlca_host::transport::iceoryx::PREFIX_ENV,
        format!("bench-{}", std::process::id()),
    );
    jitter(&name);
    round_trip(&name);
    frames_per_second(&name);
}
