//! The paper's experiments as tests, sharing one cache so that the staleness check does not run
//! them twice. Each test prints measured next to the paper's and asserts the tolerance justified
//! in `docs/validation.md`.

use vlca_tests::experiments;

fn check(id: u8) {
    let e = experiments::ALL.iter().find(|e| e.id == id);
    let Some(e) = e else {
        panic!("experiment {id} is not registered");
    };
    if e.slow && !experiments::slow_enabled() {
        println!("experiment {id} is slow: set VLCA_SLOW=1 to run it");
        return;
    }
    let Some(r) = experiments::result(id) else {
        panic!("experiment {id} did not run");
    };
    r.print();
    assert!(r.passed(), "experiment {id} failed:\n{}", r.failures());
}

/// Experiments that this repository does not reproduce yet, with the cause written in
/// `docs/validation.md` ("Not reproduced"). Their gates are unchanged: the test asserts that the
/// experiment still runs to completion (figures, no run error) and still fails a gate, so a fix
/// shows up as a failure here that asks for the id to be removed (the same pattern as
/// `KNOWN_FINDINGS` in the fault matrix). Empty since the thermal and loss refit (docs/sim.md);
/// the mechanism stays so that a regression has a place to be written down honestly.
const NOT_REPRODUCED: &[(u8, &str)] = &[];

fn check_not_reproduced(id: u8) {
    let Some((_, why)) = NOT_REPRODUCED.iter().find(|k| k.0 == id) else {
        panic!("experiment {id} is not listed in NOT_REPRODUCED");
    };
    let Some(r) = experiments::result(id) else {
        panic!("experiment {id} did not run");
    };
    r.print();
    println!("experiment {id} is not reproduced: {why}");
    assert!(
        r.completed(),
        "experiment {id} did not complete (a crash is not a known failure):\n{}",
        r.failures()
    );
    assert!(
        r.failed_a_gate(),
        "experiment {id} passes now: remove it from NOT_REPRODUCED and use check({id})"
    );
}

#[test]
fn exp01_open_loop_frequency_response() {
    check(1);
}

#[test]
fn exp02_closed_loop_frequency_response() {
    check(2);
}

#[test]
fn exp03_phase_margins() {
    check(3);
}

#[test]
fn exp04_low_frequency_error() {
    check(4);
}

#[test]
fn exp05_torque_ramp() {
    check(5);
}

#[test]
fn exp06_joint_position_step() {
    check(6);
}

#[test]
fn exp07_continuous_force() {
    check(7);
}

#[test]
fn exp08_peak_force() {
    check(8);
}

#[test]
fn exp09_impact() {
    check(9);
}

#[test]
fn exp10_osc_impedance() {
    check(10);
}

#[test]
fn exp11_osc_up_down() {
    check(11);
}

#[test]
fn exp12_motor_position() {
    check(12);
}

#[test]
fn exp13_heavy_lift() {
    check(13);
}

#[test]
fn exp14_efficiency() {
    check(14);
}

#[test]
fn exp15_materials() {
    check(15);
}

#[test]
fn exp16_beyond_the_paper() {
    check(16);
}

#[test]
fn not_reproduced_experiments_still_run_and_still_fail() {
    for (id, _) in NOT_REPRODUCED {
        check_not_reproduced(*id);
    }
}

#[test]
fn validation_table_is_fresh() {
    let doc = include_str!("../../docs/validation.md");
    let results: Vec<_> = experiments::selected()
        .filter_map(|e| experiments::result(e.id).cloned())
        .collect();
    let ids: Vec<u8> = experiments::ALL.iter().map(|e| e.id).collect();
    if let Err(e) = vlca_tests::report::check_fresh(doc, &results, &ids) {
        panic!("{e}");
    }
}
