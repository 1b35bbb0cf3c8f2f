//! `vlca flash --bus SPEC --node N|all IMAGE --sig SIGFILE --key PUBKEY`: the update over the
//! bus (`vlca_host::update`), with a progress line per node and one result per node.

use std::io::{IsTerminal, Write};
use std::time::Duration;

use anyhow::Result;
use vlca_host::flash::FlashArgs;
use vlca_host::image_sign;
use vlca_host::update::{self, Options, Progress, UpdateImage};
use vlca_host::HostError;
use vlca_protocol::NodeId;

use super::{print_json, Ctx};

fn sign_err(e: image_sign::SignError) -> HostError {
    if e.is_check() {
        HostError::Check(e.to_string())
    } else {
        HostError::File {
            path: String::new(),
            reason: e.to_string(),
        }
    }
}

/// The image, after the host's checks: a sealed header, this host's protocol, the chip of
/// `--chip` if given, and the signature against `--key` (unless `--no-verify`).
fn load(a: &FlashArgs) -> Result<UpdateImage, HostError> {
    let sig_path = a
        .sig
        .as_ref()
        .ok_or_else(|| HostError::Input("--node needs --sig SIGFILE (vlca image sign)".into()))?;
    let (header, bytes) = image_sign::update_bytes(&a.elf).map_err(sign_err)?;
    if let Some(c) = &a.chip {
        let want = vlca_image::ChipId::from_name(c)
            .ok_or_else(|| HostError::Input(format!("--chip {c}: unknown chip")))?;
        if want != header.chip {
            return Err(HostError::Check(format!(
                "{}: an image for {}, not for --chip {c}",
                a.elf.display(),
                header.chip
            )));
        }
    }
    let signature = image_sign::read_signature(sig_path).map_err(sign_err)?;
    if !a.no_verify {
        let key_path = a.key.as_ref().ok_or_else(|| {
            HostError::Input(
                "--node needs --key PUBKEY: the host checks the signature before sending".into(),
            )
        })?;
        let key = image_sign::read_public_key(key_path).map_err(sign_err)?;
        image_sign::verify(&bytes, &key, &signature).map_err(|e| {
            HostError::Check(format!(
                "{}: {e}; nothing was sent (the nodes would refuse it too)",
                sig_path.display()
            ))
        })?;
    }
    let img = UpdateImage {
        header,
        bytes,
        signature: signature.to_bytes(),
    };
    update::check_image(&img)?;
    Ok(img)
}

/// Draws the progress lines: in place on a terminal, a line per change of stage otherwise.
struct Lines {
    tty: bool,
    drawn: usize,
    last: Vec<(u8, &'static str, u32)>,
}

impl Lines {
    fn show(&mut self, p: &[Progress]) {
        let mut err = std::io::stderr().lock();
        let line = |p: &Progress| {
            let pct = (100 * u64::from(p.acked))
                .checked_div(u64::from(p.total))
                .unwrap_or(0);
            let resumed = if p.resumed_from > 0 {
                format!(", resumed at block {}", p.resumed_from)
            } else {
                String::new()
            };
            format!(
                "node {:>2}: {:<10} {:>3}% ({}/{} blocks{resumed})",
                p.id, p.stage, pct, p.acked, p.total
            )
        };
        if self.tty {
            if self.drawn > 0 {
                let _ = write!(err, "\x1b[{}A", self.drawn);
            }
            for q in p {
                let _ = writeln!(err, "\r\x1b[2K{}", line(q));
            }
            self.drawn = p.len();
        } else {
            for q in p {
                // A line when the stage changes or every quarter of the transfer.
                let quarter = (4 * q.acked).checked_div(q.total).unwrap_or(0);
                let key = (q.id, q.stage, quarter);
                if !self.last.contains(&key) {
                    self.last.retain(|k| k.0 != q.id);
                    self.last.push(key);
                    let _ = writeln!(err, "{}", line(q));
                }
            }
        }
    }
}

/// Runs the update over the bus.
pub fn run(ctx: &Ctx, a: &FlashArgs) -> Result<i32> {
    let img = load(a)?;
    if !(a.rate > 0.0 && a.rate.is_finite()) {
        return Err(HostError::Input("--rate must be > 0 frames per second".into()).into());
    }
    let mut bus = ctx.open()?;
    let which = a.node.as_deref().unwrap_or("all");
    let nodes: Vec<NodeId> = if which == "all" {
        let found = vlca_host::client::scan(bus.as_mut(), Duration::from_millis(300))?;
        if found.is_empty() {
            return Err(HostError::NoNodes { timeout_ms: 300 }.into());
        }
        found
            .iter()
            .filter_map(|e| NodeId::actuator(e.node))
            .collect()
    } else {
        let n: u8 = which
            .parse()
            .map_err(|_| HostError::Input(format!("--node {which}: a node id 1..=15 or `all`")))?;
        vec![vlca_host::client::node_id(n)?]
    };
    let old = update::versions(bus.as_mut(), &nodes, Duration::from_millis(500))?;
    let opts = Options {
        fd: a.fd,
        frames_per_s: a.rate,
        confirm: a.confirm,
        broadcast: !a.sequential,
        resume: !a.no_resume,
        ..Options::default()
    };
    if !ctx.json {
        eprintln!(
            "updating node(s) {:?} to {} ({} bytes, {}){}",
            nodes.iter().map(|n| n.raw()).collect::<Vec<_>>(),
            vlca_protocol::FwVersion {
                major: img.header.fw_version[0],
                minor: img.header.fw_version[1],
                patch: img.header.fw_version[2],
            },
            img.bytes.len(),
            if a.fd { "CAN FD" } else { "classic CAN" },
            if a.sequential {
                ", one node after another"
            } else {
                ""
            }
        );
    }
    let mut lines = Lines {
        tty: std::io::stderr().is_terminal(),
        drawn: 0,
        last: Vec::new(),
    };
    let mut results = Vec::new();
    let groups: Vec<Vec<usize>> = if a.sequential {
        (0..nodes.len()).map(|i| vec![i]).collect()
    } else {
        vec![(0..nodes.len()).collect()]
    };
    for g in groups {
        let ns: Vec<NodeId> = g.iter().map(|&i| nodes[i]).collect();
        let os: Vec<_> = g.iter().map(|&i| old[i]).collect();
        let offset = results
            .iter()
            .map(|r: &update::NodeResult| r.seconds)
            .fold(0.0, f64::max);
        let r = update::run(bus.as_mut(), &ns, &os, &img, &opts, &ctx.stop, |p| {
            if !ctx.json {
                lines.show(p)
            }
        })?;
        results.extend(r.into_iter().map(|mut r| {
            r.seconds += offset;
            r
        }));
        if ctx.stopped() {
            break;
        }
    }
    let code = update::exit_code(&results);
    if ctx.json {
        print_json(&serde_json::json!({ "nodes": results, "exit_code": code }));
    } else {
        for r in &results {
            println!(
                "node {:>2}: {:?} {} -> {} in {:.2} s{}{}",
                r.id,
                r.outcome,
                r.old_version.as_deref().unwrap_or("?"),
                r.new_version.as_deref().unwrap_or("?"),
                r.seconds,
                if r.resumed_from > 0 {
                    format!(", resumed at block {}", r.resumed_from)
                } else {
                    String::new()
                },
                r.status
                    .as_deref()
                    .map(|s| format!(" (node says {s})"))
                    .unwrap_or_default()
            );
        }
    }
    Ok(code)
}
