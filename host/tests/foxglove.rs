//! `vlca monitor --foxglove ADDR` through the binary (feature `foxglove`): an address beyond
//! loopback needs `--foxglove-bind-any` and is refused before any bus opens (exit 2); a loopback
//! address serves. The live view's channels and parameters are tested by a WebSocket client:
//! host/python/tests/test_foxglove.py (docs/host.md, "Live in Foxglove").

use std::process::{Command, Output};

fn vlca(args: &[&str]) -> Output {
    // A prefix of this process's own, so a parallel run never shares the bus.
    let prefix = format!("vlca-fgtest-{}", std::process::id());
    Command::new(env!("CARGO_BIN_EXE_vlca"))
        .env("VLCA_BUS_PREFIX", prefix)
        .args(args)
        .output()
        .expect("vlca runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn binding_beyond_loopback_needs_the_flag() {
    // A bus that cannot open (exit 3) shows that the address is refused before any bus opens.
    for addr in ["0.0.0.0:8765", "[::]:0", "192.0.2.1:8765"] {
        let out = vlca(&[
            "--bus",
            "socketcan:vlcanone0",
            "--json",
            "monitor",
            "--foxglove",
            addr,
            "--duration",
            "1",
        ]);
        let err = text(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{addr}: {err}");
        assert!(err.contains("--foxglove-bind-any"), "{addr}: {err}");
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON error object");
        assert_eq!(v["error"]["kind"], "usage", "{addr}");
    }
    // With the flag the address gets to the bind: 192.0.2.1 (a documentation address) is on no
    // interface here, so the bind itself fails (exit 3) and nothing listens beyond loopback.
    let out = vlca(&[
        "--bus",
        "socketcan:vlcanone0",
        "monitor",
        "--foxglove",
        "192.0.2.1:8765",
        "--foxglove-bind-any",
        "--duration",
        "1",
    ]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("foxglove ws://192.0.2.1:8765"), "{err}");
    // The access flags alone, and a bad address, are usage errors too.
    for args in [
        &["monitor", "--foxglove-allow-writes"][..],
        &["monitor", "--foxglove-bind-any"],
        &["monitor", "--foxglove", "8765"],
    ] {
        let out = vlca(args);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?}: {}",
            text(&out.stderr)
        );
    }
}

#[test]
fn a_loopback_address_serves_without_the_flag() {
    let bus = format!("fg{}", std::process::id());
    let out = vlca(&[
        "--bus",
        &format!("iceoryx2:{bus}"),
        "monitor",
        "--format",
        "table",
        "--foxglove",
        "127.0.0.1:0",
        "--duration",
        "0.5",
    ]);
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("foxglove: live view on ws://127.0.0.1:") && err.contains("writes off"),
        "{err}"
    );
}
