//! `vlca calibrate` against a raw simulated board (`vlca sim --model bringup`): a node that
//! refuses to enable until commissioned, then enables.

mod common;

use common::{prefix, realtime, vlca, Killed};
use std::process::Stdio;
use std::time::Duration;

fn run(p: &str, args: &[&str]) -> std::process::Output {
    let c = vlca(p, args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    common::wait_output(c, Duration::from_secs(30), &args.join(" "))
}

#[test]
fn calibrate_commissions_a_raw_board_which_then_enables() {
    let _turn = realtime();
    let p = prefix("calibrate");
    let _sim = Killed(
        vlca(
            &p,
            &[
                "sim",
                "--model",
                "bringup",
                "--seed",
                "7",
                "--speed",
                "4",
                "--duration",
                "40",
            ],
        )
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(800));
    // A raw board refuses to enable, with the fault that says why.
    let out = run(&p, &["--json", "enable"]);
    assert_eq!(out.status.code(), Some(9), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("not_commissioned"));
    // Commissioning: exit 0 and results in range.
    let out = run(&p, &["--json", "calibrate", "--node", "1"]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = &v["results"];
    let ohm = r["motor_resistance_ohm"].as_f64().unwrap();
    let henry = r["motor_inductance_h"].as_f64().unwrap();
    // The plant's R and L are the data sheet's within ±20 % (docs/sim.md "Bring-up").
    assert!(
        (0.8 * 1.03 * 0.97..=1.2 * 1.03 * 1.03).contains(&ohm),
        "{ohm}"
    );
    assert!(
        (0.8 * 0.204e-3 * 0.95..=1.2 * 0.204e-3 * 1.05).contains(&henry),
        "{henry}"
    );
    assert_eq!(r["commissioned"].as_f64(), Some(1.0));
    assert_eq!(v["saved"].as_bool(), Some(false));
    // Now it enables.
    let out = run(&p, &["enable"]);
    assert_eq!(out.status.code(), Some(0), "{out:?}");
}

#[test]
fn calibrate_without_a_node_is_a_clear_error() {
    let p = prefix("calibrate-none");
    let out = run(&p, &["calibrate", "--node", "3"]);
    assert_eq!(out.status.code(), Some(5), "{out:?}");
}
