// criterion_group! generates an undocumented function.
#![allow(missing_docs)]
//! Host cost of one current-loop step and one force-loop step of an enabled node running the
//! PD_m + DOB force controller (the most expensive path). Run with
//! `cargo bench -p vlca-firmware --bench steps`; criterion prints the time per step.
//!
//! This is the host (x86) cost; the Cortex-M4 instruction count is measured in QEMU by the
//! boards crate.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use std::time::Duration;
use vlca_firmware::modes::Setpoint;
use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_protocol::NmtCommand;

fn enabled_node() -> (Node, u64) {
    let mut node = Node::new(Config::default());
    let cs = CurrentSample {
        bus_v: 48.0,
        ..CurrentSample::default()
    };
    let fs = ForceSample {
        bus_v: 48.0,
        housing_temp_c: 25.0,
        ..ForceSample::default()
    };
    let mut t = 0u64;
    for ms in 0..10u64 {
        for _ in 0..20 {
            t += 50;
            node.current_step(Instant::from_micros(t), &cs);
        }
        node.force_step(Instant::from_micros(t), &fs);
        if ms == 1 {
            node.nmt(Instant::from_micros(t), NmtCommand::Enable);
        }
        while node.poll_tx().is_some() {}
    }
    node.command(
        Instant::from_micros(t),
        Setpoint::Force {
            force_n: 500.0,
            feed_forward_n: 0.0,
        },
    );
    (node, t)
}

fn steps(c: &mut Criterion) {
    let (mut node, mut t) = enabled_node();
    let mut k = 0i32;
    c.bench_function("current_step", |b| {
        b.iter(|| {
            k = k.wrapping_add(3);
            let s = CurrentSample {
                i_a_a: 1.0,
                i_b_a: -0.5,
                i_c_a: -0.5,
                bus_v: 48.0,
                motor_counts: k,
                hall: 0,
            };
            black_box(node.current_step(Instant::from_micros(t), black_box(&s)))
        })
    });
    let (mut node, t0) = enabled_node();
    t = t0;
    // The motor starts where the new node last saw it: left where the current-step bench took
    // it, the first force step would see a jump of millions of counts (a motor-encoder fault).
    k = 0;
    c.bench_function("force_step", |b| {
        b.iter(|| {
            t += 1000;
            k = k.wrapping_add(1);
            let s = ForceSample {
                motor_counts: k,
                deflection_abs_counts: 90,
                deflection_quad_counts: 900 + (k & 7),
                bus_v: 48.0,
                housing_temp_c: 25.0,
                load_cell_n: 495.0,
                ..ForceSample::default()
            };
            // Keep the watchdog fed so the node stays enabled.
            node.command(
                Instant::from_micros(t),
                Setpoint::Force {
                    force_n: 500.0,
                    feed_forward_n: 0.0,
                },
            );
            node.force_step(Instant::from_micros(t), black_box(&s));
            while node.poll_tx().is_some() {}
        })
    });
    assert!(
        node.state().bridge_active(),
        "bench node left the enabled state: {:?}",
        node.fault()
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .sample_size(20);
    targets = steps
}
criterion_main!(benches);
