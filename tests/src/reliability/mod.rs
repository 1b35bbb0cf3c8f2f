//! Reliability and safety (`docs/reliability.md`): the fault-injection matrix, its report, and the
//! bench the reliability tests share.
//!
//! - [`harness`]: one actuator with its real firmware node and a host on the simulated bus,
//!   every step checked against the core's invariants;
//! - [`matrix`]: the sixteen scenarios of the fault matrix (some split in two), each returning an
//!   [`matrix::Outcome`];
//! - [`report`]: the table in `docs/reliability.md`
//!   (`cargo run -p vlca-tests --bin reliability-report`) and its staleness check.

pub mod harness;
pub mod matrix;
pub mod report;
