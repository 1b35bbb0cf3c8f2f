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

/// A minimal ELF32 with one loadable segment at `origin` holding `data` (test images for the
/// flash and signing commands).
pub fn elf_with(origin: u32, data: &[u8]) -> Vec<u8> {
    let mut e = vec![0u8; 0x100];
    e[..4].copy_from_slice(b"\x7fELF");
    e[4] = 1; // 32 bit
    e[5] = 1; // little endian
    e[28..32].copy_from_slice(&52u32.to_le_bytes()); // phoff
    e[42..44].copy_from_slice(&32u16.to_le_bytes()); // phentsize
    e[44..46].copy_from_slice(&1u16.to_le_bytes()); // phnum
    let offset = e.len() as u32;
    e[52..56].copy_from_slice(&1u32.to_le_bytes()); // PT_LOAD
    e[56..60].copy_from_slice(&offset.to_le_bytes());
    e[60..64].copy_from_slice(&origin.to_le_bytes());
    e[64..68].copy_from_slice(&origin.to_le_bytes());
    e[68..72].copy_from_slice(&(data.len() as u32).to_le_bytes());
    e[72..76].copy_from_slice(&(data.len() as u32).to_le_bytes());
    e.extend_from_slice(data);
    e
}
