//! The fault matrix (`docs/reliability.md`, "Fault matrix"): every scenario passes, and the
//! committed table equals a fresh run.
//!
//! `cargo test -p vlca-tests --test reliability_matrix -- --nocapture` runs the fast rows;
//! `VLCA_SLOW=1` adds the slow ones (CI sets it); `VLCA_SCENARIO=<row>` runs one row only.

use std::time::Instant;
use vlca_tests::reliability::matrix::{run, Outcome, KNOWN_FINDINGS, SCENARIOS};
use vlca_tests::reliability::report::{committed_rows, row, slow_enabled};

fn timed(id: &str) -> Outcome {
    let t0 = Instant::now();
    let o = run(id);
    println!("{}   [{:.1} s wall]", row(&o), t0.elapsed().as_secs_f64());
    o
}

#[test]
fn fault_matrix_passes_and_the_table_is_fresh() {
    if let Ok(id) = std::env::var("VLCA_SCENARIO") {
        let o = timed(&id);
        let known = KNOWN_FINDINGS.iter().any(|k| k.0 == o.id);
        assert!(o.passed() != known, "scenario {id}: {}", o.failures());
        return;
    }
    let slow = slow_enabled();
    let outcomes: Vec<Outcome> = SCENARIOS
        .iter()
        .filter(|s| slow || !s.2)
        .map(|s| timed(s.0))
        .collect();
    let failed: Vec<String> = outcomes
        .iter()
        .filter(|o| o.passed() == KNOWN_FINDINGS.iter().any(|k| k.0 == o.id))
        .map(|o| {
            if o.passed() {
                format!("{}: passes now; remove it from KNOWN_FINDINGS", o.id)
            } else {
                format!("{}: {}", o.id, o.failures())
            }
        })
        .collect();
    assert!(
        failed.is_empty(),
        "failed scenarios:\n{}",
        failed.join("\n")
    );

    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/reliability.md"
    ))
    .expect("docs/reliability.md");
    let committed = committed_rows(&doc).expect("table markers");
    for o in &outcomes {
        let fresh = row(o);
        let old = committed
            .iter()
            .find(|(id, _)| id == o.id)
            .map(|(_, r)| r.as_str());
        assert_eq!(
            old,
            Some(fresh.as_str()),
            "docs/reliability.md row {} is stale: run `cargo run -p vlca-tests --bin reliability-report`",
            o.id
        );
    }
    assert_eq!(
        committed.len(),
        SCENARIOS.len(),
        "the committed table lacks rows"
    );
}
