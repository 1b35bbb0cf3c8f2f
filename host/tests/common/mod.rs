//! What the process-level tests share: the `vlca` binary on a bus prefix of its own, turns for
//! the real-time tests, and children that die with the test.

#![allow(dead_code)]

use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// The binary under test.
pub const VLCA: &str = env!("CARGO_BIN_EXE_vlca");

/// The tests that run a real-time simulator take turns: on a 2-core machine, two paced
/// simulators and their hosts spinning at once would measure the scheduler, not vlca.
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Takes this test's turn among the real-time tests of the binary.
pub fn realtime() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// A bus prefix no other test run uses.
pub fn prefix(tag: &str) -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    format!("e2e-{tag}-{}-{nanos:x}", std::process::id())
}

/// `vlca ARGS` on bus prefix `prefix`.
pub fn vlca(prefix: &str, args: &[&str]) -> Command {
    let mut c = Command::new(VLCA);
    c.env("VLCA_BUS_PREFIX", prefix).args(args);
    c
}

/// A child process killed when the test ends, however it ends.
pub struct Killed(pub Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Waits up to `timeout` for `c` to exit and returns its output; panics on a timeout.
pub fn wait_output(mut c: Child, timeout: Duration, what: &str) -> std::process::Output {
    let start = Instant::now();
    loop {
        if c.try_wait().unwrap().is_some() {
            return c.wait_with_output().unwrap();
        }
        if start.elapsed() > timeout {
            let _ = c.kill();
            panic!("{what} did not finish within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Sends signal `sig` (a `kill -s` name such as `TERM`) to `c`.
pub fn signal(c: &Child, sig: &str) {
    let st = Command::new("kill")
        .args(["-s", sig, &c.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success(), "kill -s {sig} failed");
}
