//! `vlca flash --bus` against simulated boards that take updates (`vlca sim --update-key`):
//! both nodes of a bus updated at once (classic CAN and CAN FD), a signature refused by the
//! host and by the node, a killed or Ctrl-C'd update resumed (or begun again with
//! `--no-resume`), an enabled node's refusal, and twelve nodes on three buses at once
//! (docs/flashing.md, "Update over the bus").

mod common;

use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};
use std::time::Duration;

use common::{elf_with, prefix, realtime, signal, vlca, wait_output, Killed};
use vlca_image::{ChipId, Header, HEADER_LEN, HEADER_OFFSET};

/// Exit codes of `vlca` (`vlca_host::error::exit`).
const REJECTED: i32 = 6;
const CHECK: i32 = 7;

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vlca-flash-bus-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A sealed STM32G431 image ELF of `len` bytes and version 2.0.0 (the served boards run 1.0.0).
fn image_v2(path: &Path, len: usize) {
    let chip = ChipId::Stm32g431cb;
    let map = chip.memory_map();
    let mut img: Vec<u8> = (0..len as u32).map(|i| (i * 13 % 251) as u8).collect();
    img[HEADER_OFFSET..HEADER_OFFSET + HEADER_LEN].copy_from_slice(
        &Header::unsealed(chip, vlca_protocol::PROTOCOL_HASH as u64, [2, 0, 0]).to_bytes(),
    );
    let mut elf = elf_with(map.flash_origin, &img);
    vlca_image::elf::seal_elf(&mut elf, map.flash_origin, map.flash_len, map.fill).unwrap();
    std::fs::write(path, &elf).unwrap();
}

/// Keys `a` (the boards trust it) and `b` (another owner's), an image signed with each.
struct Files {
    d: PathBuf,
    /// The v2 image's length, bytes.
    len: usize,
}

impl Files {
    fn new(tag: &str, len: usize) -> Self {
        let d = dir(tag);
        for k in ["a", "b"] {
            let out = vlca("none", &["image", "keygen", "--out", s(&d.join(k))])
                .output()
                .unwrap();
            assert!(out.status.success(), "{out:?}");
        }
        image_v2(&d.join("v2.elf"), len);
        for k in ["a", "b"] {
            let key = d.join(k).join("update-key.sec");
            let sig = d.join(format!("v2.{k}.sig"));
            let out = vlca(
                "none",
                &[
                    "image",
                    "sign",
                    s(&d.join("v2.elf")),
                    "--key",
                    s(&key),
                    "-o",
                    s(&sig),
                ],
            )
            .output()
            .unwrap();
            assert!(out.status.success(), "{out:?}");
        }
        Self { d, len }
    }
    fn p(&self, name: &str) -> String {
        s(&self.d.join(name)).to_string()
    }
    fn pubkey(&self) -> String {
        self.p("a/update-key.pub")
    }
}

/// `vlca sim --nodes N --update-key` on `prefix`, given time to come up.
fn serve(p: &str, f: &Files, nodes: u8) -> Killed {
    serve_with(p, f, &["--nodes", &nodes.to_string()])
}

/// `vlca sim EXTRA --update-key` on `prefix`, given time to come up.
fn serve_with(p: &str, f: &Files, extra: &[&str]) -> Killed {
    let key = f.pubkey();
    let mut a = vec!["sim"];
    a.extend_from_slice(extra);
    a.extend_from_slice(&["--update-key", &key, "--duration", "120"]);
    let child = vlca(p, &a)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(800));
    Killed(child)
}

fn flash(p: &str, f: &Files, extra: &[&str]) -> Output {
    let mut args = vec!["--json", "flash", "--node", "all"];
    args.extend_from_slice(extra);
    let c = vlca(p, &args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _ = f;
    wait_output(c, Duration::from_secs(90), "vlca flash --bus")
}

fn json(out: &Output) -> serde_json::Value {
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "{e}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    })
}

/// The firmware versions `vlca scan` reports, by node.
fn scan(p: &str) -> Vec<(u64, String)> {
    scan_on(p, "iceoryx2:vlca")
}

/// The firmware versions `vlca scan` reports on bus `spec`, by node.
fn scan_on(p: &str, spec: &str) -> Vec<(u64, String)> {
    let out = vlca(p, &["--json", "--bus", spec, "scan"])
        .output()
        .unwrap();
    let v = json(&out);
    v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            (
                n["node"].as_u64().unwrap(),
                n["firmware"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

fn good(f: &Files) -> Vec<String> {
    vec![
        f.p("v2.elf"),
        "--sig".into(),
        f.p("v2.a.sig"),
        "--key".into(),
        f.pubkey(),
    ]
}

fn args(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn flash_bus_updates_both_nodes_to_version_2_and_scan_shows_it() {
    let _turn = realtime();
    let p = prefix("flash-all");
    let f = Files::new("all", 6000);
    let _sim = serve(&p, &f, 2);
    assert_eq!(
        scan(&p),
        [(1, "1.0.0".to_string()), (2, "1.0.0".to_string())]
    );
    let mut a = good(&f);
    a.push("--confirm".into());
    let out = flash(&p, &f, &args(&a));
    let v = json(&out);
    assert_eq!(out.status.code(), Some(0), "{v}");
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 2, "{v}");
    for n in nodes {
        assert_eq!(n["outcome"], "updated", "{v}");
        assert_eq!(n["old_version"], "1.0.0", "{v}");
        assert_eq!(n["new_version"], "2.0.0", "{v}");
        // Broadcast: each node counted every block it got, and no node needed many resends.
        let (sent, blocks) = (
            n["blocks_sent"].as_u64().unwrap(),
            n["blocks"].as_u64().unwrap(),
        );
        assert!(sent >= blocks && sent < blocks * 2, "{v}");
    }
    assert_eq!(
        scan(&p),
        [(1, "2.0.0".to_string()), (2, "2.0.0".to_string())]
    );
    // Confirmed: a second update is accepted (a trial image would refuse it, trial_pending).
    let out = flash(&p, &f, &args(&good(&f)));
    assert_eq!(out.status.code(), Some(0), "{}", json(&out));
}

#[test]
fn a_wrong_signature_is_refused_by_the_host_and_by_the_node() {
    let _turn = realtime();
    let p = prefix("flash-sig");
    let f = Files::new("sig", 3000);
    let _sim = serve(&p, &f, 1);
    // Signed with key b, checked against key a: the host refuses before sending anything.
    let out = flash(
        &p,
        &f,
        &[
            &f.p("v2.elf"),
            "--sig",
            &f.p("v2.b.sig"),
            "--key",
            &f.pubkey(),
        ],
    );
    assert_eq!(out.status.code(), Some(CHECK), "{out:?}");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("nothing was sent"),
        "{out:?}"
    );
    // Sent anyway: the node verifies it at the commit and refuses it.
    let out = flash(
        &p,
        &f,
        &[&f.p("v2.elf"), "--sig", &f.p("v2.b.sig"), "--no-verify"],
    );
    let v = json(&out);
    assert_eq!(out.status.code(), Some(REJECTED), "{v}");
    assert_eq!(v["nodes"][0]["outcome"], "refused", "{v}");
    assert_eq!(v["nodes"][0]["status"], "bad_signature", "{v}");
    assert_eq!(scan(&p), [(1, "1.0.0".to_string())]);
}

/// Starts `vlca flash --node all` with `a` and stops it once its progress lines say 30 % of
/// the transfer is acknowledged: at least two of the six pages are written by then (a node
/// acknowledges a page once it is written). SIGKILL: no abort reaches the nodes; with
/// `ctrl_c`, SIGINT: the host aborts the sessions and exits 130. The nodes still run 1.0.0.
fn kill_mid_transfer(p: &str, a: &[String], ctrl_c: bool) {
    stop_at(p, a, ctrl_c, "all", 30);
    assert_eq!(
        scan(p),
        [(1, "1.0.0".to_string()), (2, "1.0.0".to_string())]
    );
}

/// Starts `vlca flash --node NODE` with `a` and stops it (as [`kill_mid_transfer`]) once a
/// progress line says `pct` % or more is acknowledged.
fn stop_at(p: &str, a: &[String], ctrl_c: bool, node: &str, pct: u32) {
    use std::io::BufRead;
    let mut argv = vec!["flash", "--node", node];
    argv.extend(args(a));
    let mut c = vlca(p, &argv)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Read on a thread to the end: a closed stderr would fail the host's own messages.
    let err = std::io::BufReader::new(c.stderr.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in err.lines().map_while(|l| l.ok()) {
            let _ = tx.send(line);
        }
    });
    let mut seen = Vec::new();
    while let Ok(line) = rx.recv_timeout(Duration::from_secs(30)) {
        // "node  1: sending     34% (694/2011 blocks)"
        let got = line
            .split('%')
            .next()
            .and_then(|h| h.rsplit(' ').next())
            .and_then(|n| n.parse::<u32>().ok());
        let far = line.contains("sending") && got.is_some_and(|p| p >= pct);
        seen.push(line);
        if far {
            break;
        }
    }
    assert!(
        c.try_wait().unwrap().is_none(),
        "the update ended before the kill: {seen:?}"
    );
    if ctrl_c {
        let pid = c.id().to_string();
        let sent = std::process::Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap();
        assert!(sent.success());
        let code = wait_output(c, Duration::from_secs(20), "vlca flash after Ctrl-C")
            .status
            .code();
        assert_eq!(code, Some(130), "{seen:?}");
    } else {
        c.kill().unwrap();
        let _ = c.wait();
    }
    println!("stopped after: {seen:?}");
    assert!(
        seen.iter().any(|l| l.contains("sending")),
        "no progress: {seen:?}"
    );
}

/// One node's transfer figures from a `vlca flash --json` run: id, the block it resumed at,
/// the blocks sent to it and the transfer's blocks.
struct Sent {
    id: u64,
    from: u64,
    sent: u64,
    blocks: u64,
}

/// Runs the update `a` to completion after an interrupted one: exit 0, both nodes on 2.0.0
/// (their results and `vlca scan`); prints each node's figures after `what` and returns them.
fn rerun(p: &str, f: &Files, a: &[String], what: &str) -> Vec<Sent> {
    let out = flash(p, f, &args(a));
    let v = json(&out);
    assert_eq!(out.status.code(), Some(0), "{v}");
    let at = |n: &serde_json::Value, k: &str| n[k].as_u64().unwrap();
    let sent: Vec<Sent> = v["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            assert_eq!(n["new_version"], "2.0.0", "{v}");
            Sent {
                id: at(n, "id"),
                from: at(n, "resumed_from"),
                sent: at(n, "blocks_sent"),
                blocks: at(n, "blocks"),
            }
        })
        .collect();
    for n in &sent {
        println!(
            "node {}, {} B, classic CAN, {what}: resumed at block {}, {} blocks sent of the \
             transfer's {}",
            n.id, f.len, n.from, n.sent, n.blocks
        );
    }
    assert_eq!(
        scan(p),
        [(1, "2.0.0".to_string()), (2, "2.0.0".to_string())]
    );
    sent
}

/// Interrupts an update of two nodes mid-transfer (a kill, or Ctrl-C), then checks that the
/// next run resumes each node past block 0 and sends fewer blocks than the transfer has.
fn resumed_after(tag: &str, ctrl_c: bool) {
    let _turn = realtime();
    let p = prefix(&format!("flash-{tag}"));
    let f = Files::new(tag, 12000);
    let _sim = serve(&p, &f, 2);
    let a = good(&f);
    kill_mid_transfer(&p, &a, ctrl_c);
    let what = if ctrl_c {
        "after Ctrl-C"
    } else {
        "after a kill"
    };
    for n in rerun(&p, &f, &a, what) {
        assert!(n.from > 0 && n.sent < n.blocks, "node {}", n.id);
    }
}

#[test]
fn a_killed_update_leaves_version_1_and_a_second_run_succeeds() {
    // The nodes' sessions are still open (they close 5 s after the last frame): the second
    // run resumes each from its last written page.
    resumed_after("kill", false);
}

#[test]
fn an_update_stopped_by_ctrl_c_is_resumed_by_the_next_run() {
    // The abort closes the sessions at once; the nodes keep their written pages.
    resumed_after("ctrl-c", true);
}

#[test]
fn nodes_resumed_at_different_blocks_are_caught_up_and_both_updated() {
    let _turn = realtime();
    let p = prefix("flash-apart");
    let f = Files::new("apart", 12000);
    let _sim = serve(&p, &f, 2);
    let a = good(&f);
    kill_mid_transfer(&p, &a, false);
    // Node 1 alone gets further (it resumes, and is stopped again past 60 %).
    stop_at(&p, &a, false, "1", 60);
    let sent = rerun(&p, &f, &a, "nodes apart");
    let by_id = |id: u64| sent.iter().find(|n| n.id == id).unwrap();
    let (n1, n2) = (by_id(1), by_id(2));
    assert!(n1.from > n2.from && n2.from > 0);
    for n in [n1, n2] {
        assert!(n.sent < n.blocks, "node {}", n.id);
    }
}

#[test]
fn no_resume_begins_every_node_at_block_0() {
    let _turn = realtime();
    let p = prefix("flash-no-resume");
    let f = Files::new("no-resume", 12000);
    let _sim = serve(&p, &f, 2);
    let a = good(&f);
    kill_mid_transfer(&p, &a, false);
    let mut b = a.clone();
    b.push("--no-resume".into());
    for n in rerun(&p, &f, &b, "after a kill, --no-resume") {
        assert_eq!(n.from, 0, "node {}", n.id);
        assert!(n.sent >= n.blocks, "node {}", n.id);
    }
}

#[test]
fn an_enabled_node_refuses_and_the_host_says_so() {
    let _turn = realtime();
    let p = prefix("flash-enabled");
    let f = Files::new("enabled", 3000);
    let _sim = serve(&p, &f, 2);
    // Node 2 enabled and streaming zero current for the whole update.
    let stream = vlca(
        &p,
        &[
            "stream",
            "--node",
            "2",
            "--mode",
            "current",
            "--wave",
            "step:0",
            "--duration",
            "20",
        ],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    let _stream = Killed(stream);
    std::thread::sleep(Duration::from_millis(1500));
    let out = flash(&p, &f, &args(&good(&f)));
    let v = json(&out);
    assert_eq!(out.status.code(), Some(REJECTED), "{v}");
    let by_id = |id: u64| {
        v["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["id"] == id)
            .cloned()
            .unwrap()
    };
    assert_eq!(by_id(1)["outcome"], "updated", "{v}");
    assert_eq!(by_id(2)["outcome"], "refused", "{v}");
    assert_eq!(by_id(2)["status"], "not_disabled", "{v}");
    assert_eq!(
        scan(&p),
        [(1, "2.0.0".to_string()), (2, "1.0.0".to_string())]
    );
}

/// The figure of docs/flashing.md ("Updating several nodes"): four nodes, one 12 KiB image,
/// broadcast against one node after another. Printed with `--nocapture`.
#[test]
fn four_nodes_at_once_take_less_time_than_one_after_another() {
    let _turn = realtime();
    let p = prefix("flash-four");
    let f = Files::new("four", 12 * 1024);
    let _sim = serve(&p, &f, 4);
    let mut seconds = Vec::new();
    for mode in [None, Some("--sequential")] {
        let mut a = good(&f);
        a.push("--confirm".into());
        a.extend(mode.map(String::from));
        let out = flash(&p, &f, &args(&a));
        let v = json(&out);
        assert_eq!(out.status.code(), Some(0), "{v}");
        let nodes = v["nodes"].as_array().unwrap();
        assert_eq!(nodes.len(), 4, "{v}");
        let s = nodes
            .iter()
            .map(|n| n["seconds"].as_f64().unwrap())
            .fold(0.0, f64::max);
        let blocks: u64 = nodes
            .iter()
            .map(|n| n["blocks_sent"].as_u64().unwrap())
            .sum();
        println!(
            "4 nodes, 12 KiB, classic CAN, {}: {s:.2} s, {blocks} blocks counted over the nodes",
            mode.unwrap_or("broadcast")
        );
        seconds.push(s);
    }
    assert!(seconds[0] < seconds[1] * 0.6, "{seconds:?}");
}

/// Data blocks of a transfer of a `len`-byte image: the 64-byte signature, then the image,
/// in blocks of `block` bytes.
fn blocks_of(len: usize, block: usize) -> u64 {
    (64 + len).div_ceil(block) as u64
}

#[test]
fn flash_bus_fd_updates_both_nodes_in_fd_blocks() {
    let _turn = realtime();
    let p = prefix("flash-fd");
    let len = 6000;
    let f = Files::new("fd", len);
    // The virtual bus carries CAN FD frames (1/5 Mbit/s on the simulated wire): no flag.
    let _sim = serve(&p, &f, 2);
    let mut a = good(&f);
    a.extend(["--fd".to_string(), "--confirm".to_string()]);
    let out = flash(&p, &f, &args(&a));
    let v = json(&out);
    assert_eq!(out.status.code(), Some(0), "{v}");
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 2, "{v}");
    let (fd, classic) = (blocks_of(len, 62), blocks_of(len, 6));
    for n in nodes {
        assert_eq!(n["outcome"], "updated", "{v}");
        assert_eq!(n["new_version"], "2.0.0", "{v}");
        // The FD path: 62-byte blocks, not the classic 6-byte ones.
        let blocks = n["blocks"].as_u64().unwrap();
        assert_eq!(blocks, fd, "{v}");
        assert_ne!(blocks, classic, "{v}");
        let sent = n["blocks_sent"].as_u64().unwrap();
        assert!(sent >= blocks && sent < blocks * 2, "{v}");
    }
    assert_eq!(
        scan(&p),
        [(1, "2.0.0".to_string()), (2, "2.0.0".to_string())]
    );
}

/// `vlca --json flash --node all EXTRA` interrupted with SIGINT once its progress lines
/// (stderr, also under --json) show acknowledged blocks; its output, when the signal was sent,
/// and the progress lines seen.
fn interrupted_flash(p: &str, extra: &[String]) -> (Output, std::time::Instant, Vec<String>) {
    let mut argv = vec!["--json", "flash", "--node", "all"];
    argv.extend(args(extra));
    let mut c = vlca(p, &argv)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The progress lines (stderr, also under --json): wait until blocks are acknowledged.
    let stderr = c.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for l in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    let start = std::time::Instant::now();
    let mut seen = Vec::new();
    let flowing = loop {
        let Ok(l) = rx.recv_timeout(Duration::from_secs(20)) else {
            break false;
        };
        seen.push(l.clone());
        // "node  1: sending     25% (670/2677 blocks)"
        let acked = l
            .split_once('(')
            .and_then(|(_, r)| r.split_once('/'))
            .and_then(|(n, _)| n.parse::<u64>().ok());
        if l.contains("sending") && acked.is_some_and(|n| n > 0) {
            break true;
        }
        assert!(start.elapsed() < Duration::from_secs(20), "{seen:?}");
    };
    assert!(flowing, "no blocks flowed: {seen:?}");
    signal(&c, "INT");
    let stopped = std::time::Instant::now();
    let out = wait_output(c, Duration::from_secs(20), "interrupted vlca flash");
    (out, stopped, seen)
}

#[test]
fn ctrl_c_aborts_the_update_leaves_version_1_and_a_second_run_succeeds() {
    let _turn = realtime();
    let p = prefix("flash-int");
    let f = Files::new("int", 16000);
    let _sim = serve(&p, &f, 2);
    let a = good(&f);
    let (out, stopped, seen) = interrupted_flash(&p, &a);
    let v = json(&out);
    assert_eq!(out.status.code(), Some(130), "{v} {seen:?}");
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 2, "{v}");
    for n in nodes {
        assert_eq!(n["outcome"], "interrupted", "{v}");
        let (sent, blocks) = (
            n["blocks_sent"].as_u64().unwrap(),
            n["blocks"].as_u64().unwrap(),
        );
        assert!(sent < blocks, "stopped mid-transfer: {v}");
    }
    // The abort got through: the nodes' sessions are closed at once (a dead host's stay open
    // 5 s, and an open session refuses an enable as busy).
    let en = vlca(&p, &["enable", "--node", "1,2"]).output().unwrap();
    assert!(
        stopped.elapsed() < Duration::from_secs(4),
        "the enable came too late to tell"
    );
    assert_eq!(en.status.code(), Some(0), "{en:?}");
    let dis = vlca(&p, &["disable", "--node", "1,2"]).output().unwrap();
    assert_eq!(dis.status.code(), Some(0), "{dis:?}");
    assert_eq!(
        scan(&p),
        [(1, "1.0.0".to_string()), (2, "1.0.0".to_string())]
    );
    let mut a = good(&f);
    a.push("--confirm".into());
    let out = flash(&p, &f, &args(&a));
    let v = json(&out);
    assert_eq!(out.status.code(), Some(0), "{v}");
    assert_eq!(
        scan(&p),
        [(1, "2.0.0".to_string()), (2, "2.0.0".to_string())]
    );
}

/// The "12 nodes on 3 buses" figure of docs/flashing.md: `vlca sim --buses 3 --nodes 4`, one
/// `vlca flash` over the map updating all twelve at once (one thread per bus), the served
/// boards' whole 16 KiB active partition. The wall time is printed with `--nocapture`.
#[test]
fn twelve_nodes_on_three_buses_are_updated_at_once() {
    let _turn = realtime();
    let p = prefix("flash-fleet");
    let len = 16 * 1024;
    let f = Files::new("fleet", len);
    let _sim = serve_with(&p, &f, &["--buses", "3", "--nodes", "4"]);
    let mut argv: Vec<String> = vec!["--json".into()];
    for b in 1..=3 {
        argv.extend(["--bus".into(), format!("bus{b}=iceoryx2:bus{b}")]);
    }
    argv.extend(["flash".into(), "--node".into(), "all".into()]);
    argv.extend(good(&f));
    argv.push("--confirm".into());
    let start = std::time::Instant::now();
    let c = vlca(&p, &args(&argv))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_output(c, Duration::from_secs(90), "vlca flash over three buses");
    let wall = start.elapsed().as_secs_f64();
    let v = json(&out);
    assert_eq!(out.status.code(), Some(0), "{v}");
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 12, "{v}");
    let mut seen = Vec::new();
    for n in nodes {
        assert_eq!(n["outcome"], "updated", "{v}");
        assert_eq!(n["new_version"], "2.0.0", "{v}");
        assert_eq!(n["blocks"].as_u64(), Some(blocks_of(len, 6)), "{v}");
        seen.push((
            n["bus"].as_str().unwrap().to_string(),
            n["id"].as_u64().unwrap(),
        ));
    }
    seen.sort();
    let want: Vec<(String, u64)> = (1..=3)
        .flat_map(|b| (1..=4).map(move |i| (format!("bus{b}"), i)))
        .collect();
    assert_eq!(seen, want, "{v}");
    let slowest = nodes
        .iter()
        .map(|n| n["seconds"].as_f64().unwrap())
        .fold(0.0, f64::max);
    println!(
        "12 nodes on 3 buses, {len} bytes, classic CAN, broadcast, --confirm: {wall:.2} s wall \
         (the command, scans included), slowest node {slowest:.2} s"
    );
    for b in 1..=3 {
        let spec = format!("iceoryx2:bus{b}");
        assert_eq!(
            scan_on(&p, &spec),
            (1..=4)
                .map(|i| (i, "2.0.0".to_string()))
                .collect::<Vec<_>>(),
            "{spec}"
        );
    }
    assert!(wall <= 10.0, "{wall:.2} s for 12 nodes on 3 buses");
}

/// `--node` lists over a map: only the nodes named are updated, a bus left out is untouched,
/// and a bus where nobody answers is that bus's error while the others go on.
#[test]
fn a_node_list_over_several_buses_updates_only_those_and_reports_a_silent_bus() {
    let _turn = realtime();
    let p = prefix("flash-list");
    let f = Files::new("list", 3000);
    let _sim = serve_with(&p, &f, &["--buses", "2", "--nodes", "2"]);
    let mut argv: Vec<String> = vec!["--json".into()];
    for b in ["bus1", "bus2", "ghost"] {
        argv.extend(["--bus".into(), format!("{b}=iceoryx2:{b}")]);
    }
    argv.extend(["flash".into(), "--node".into(), "bus1/2,ghost/all".into()]);
    argv.extend(good(&f));
    let c = vlca(&p, &args(&argv))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_output(c, Duration::from_secs(60), "vlca flash with a node list");
    let v = json(&out);
    // ghost has no nodes: exit 5 (no node), reported as its error; bus1/2 is updated anyway.
    assert_eq!(out.status.code(), Some(5), "{v}");
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 1, "{v}");
    assert_eq!(nodes[0]["bus"], "bus1", "{v}");
    assert_eq!(nodes[0]["id"], 2, "{v}");
    assert_eq!(nodes[0]["outcome"], "updated", "{v}");
    let errors = v["errors"].as_array().unwrap();
    assert_eq!(errors.len(), 1, "{v}");
    assert_eq!(errors[0]["bus"], "ghost", "{v}");
    assert_eq!(errors[0]["code"], 5, "{v}");
    assert_eq!(
        scan_on(&p, "iceoryx2:bus1"),
        [(1, "1.0.0".to_string()), (2, "2.0.0".to_string())]
    );
    assert_eq!(
        scan_on(&p, "iceoryx2:bus2"),
        [(1, "1.0.0".to_string()), (2, "1.0.0".to_string())]
    );
}

/// Ctrl-C during the first node of `--sequential`: that node is aborted, and the one never
/// begun is reported too, both `interrupted`, both still on 1.0.0.
#[test]
fn ctrl_c_in_a_sequential_update_reports_every_node_interrupted() {
    let _turn = realtime();
    let p = prefix("flash-int-seq");
    let f = Files::new("int-seq", 16000);
    let _sim = serve(&p, &f, 2);
    let mut a = good(&f);
    a.push("--sequential".into());
    let (out, _, seen) = interrupted_flash(&p, &a);
    let v = json(&out);
    assert_eq!(out.status.code(), Some(130), "{v} {seen:?}");
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 2, "{v}");
    for n in nodes {
        assert_eq!(n["outcome"], "interrupted", "{v}");
        assert_eq!(n["old_version"], "1.0.0", "{v}");
    }
    assert_eq!(
        nodes[1]["blocks_sent"], 0,
        "the second node was never begun: {v}"
    );
    assert_eq!(
        scan(&p),
        [(1, "1.0.0".to_string()), (2, "1.0.0".to_string())]
    );
}
