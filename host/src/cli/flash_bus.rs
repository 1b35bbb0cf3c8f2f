//! `vlca flash --bus SPEC --node N|all IMAGE --sig SIGFILE --key PUBKEY`: the update over the
//! bus (`vlca_host::update`), with a progress line per node and one result per node. With a
//! map of several buses (`--bus NAME=SPEC ...`, `--robot`) every bus is updated at once, one
//! thread each.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::Duration;

use anyhow::Result;
use vlca_host::error::exit;
use vlca_host::flash::FlashArgs;
use vlca_host::image_sign;
use vlca_host::robot::{BusMap, Target};
use vlca_host::transport::{self, BusSpec};
use vlca_host::update::{self, Options, Outcome, Progress, UpdateImage};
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

/// Draws the progress lines: in place on a terminal, a line per change of stage otherwise
/// (also under `--json`, on stderr, so that a script sees the transfer move).
struct Lines {
    tty: bool,
    drawn: usize,
    last: Vec<(String, &'static str, u32)>,
}

impl Lines {
    fn show(&mut self, p: &[(String, Progress)]) {
        let mut err = std::io::stderr().lock();
        let line = |label: &str, p: &Progress| {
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
                label, p.stage, pct, p.acked, p.total
            )
        };
        if self.tty {
            if self.drawn > 0 {
                let _ = write!(err, "\x1b[{}A", self.drawn);
            }
            for (l, q) in p {
                let _ = writeln!(err, "\r\x1b[2K{}", line(l, q));
            }
            self.drawn = p.len();
        } else {
            for (l, q) in p {
                // A line when the stage changes or every quarter of the transfer.
                let quarter = (4 * q.acked).checked_div(q.total).unwrap_or(0);
                if !self
                    .last
                    .iter()
                    .any(|k| &k.0 == l && k.1 == q.stage && k.2 == quarter)
                {
                    self.last.retain(|k| &k.0 != l);
                    self.last.push((l.clone(), q.stage, quarter));
                    let _ = writeln!(err, "{}", line(l, q));
                }
            }
        }
    }
}

/// One bus's part of a run: its index in the map, and its nodes (`None`: every node that
/// answers a scan of it).
#[derive(Clone, Debug, PartialEq)]
struct BusPlan {
    bus: usize,
    nodes: Option<Vec<NodeId>>,
}

/// The buses and nodes of `--node`: `all` (every node on every bus), or a comma-separated
/// list of node ids (one bus), `BUS/NODE`, `BUS/all` and joint names.
fn plan(map: &BusMap, which: &str) -> Result<Vec<BusPlan>, HostError> {
    let mut out: Vec<BusPlan> = Vec::new();
    let add = |out: &mut Vec<BusPlan>, bus: usize, node: Option<NodeId>, item: &str| {
        let i = match out.iter().position(|p| p.bus == bus) {
            Some(i) => i,
            None => {
                out.push(BusPlan {
                    bus,
                    nodes: Some(Vec::new()),
                });
                out.len() - 1
            }
        };
        let p = &mut out[i];
        match (node, &mut p.nodes) {
            (None, _) => p.nodes = None,
            (Some(_), None) => {}
            (Some(n), Some(ns)) if ns.contains(&n) => {
                return Err(HostError::Input(format!("--node: {item} is given twice")))
            }
            (Some(n), Some(ns)) => ns.push(n),
        }
        Ok(())
    };
    for item in which.split(',').map(str::trim) {
        if item.is_empty() {
            return Err(HostError::Input(format!(
                "--node {which}: an empty entry (node ids, BUS/NODE, BUS/all or `all`, \
                 separated by commas)"
            )));
        }
        if item == "all" {
            for b in 0..map.buses.len() {
                add(&mut out, b, None, item)?;
            }
            continue;
        }
        if let Some(bus) = item.strip_suffix("/all") {
            let b = map.index(bus).ok_or_else(|| {
                HostError::Input(format!(
                    "--node {item}: unknown bus `{bus}` (buses: {})",
                    map.names().join(", ")
                ))
            })?;
            add(&mut out, b, None, item)?;
            continue;
        }
        let t = map.resolve(item)?;
        add(&mut out, t.bus, Some(t.node), item)?;
    }
    out.sort_by_key(|p| p.bus);
    Ok(out)
}

/// What every bus's thread shares.
struct Run<'a> {
    img: &'a UpdateImage,
    opts: Options,
    sequential: bool,
    json: bool,
    stop: &'a AtomicBool,
}

/// One bus's update: its own transport, its scan (for `all`), the versions, and
/// `update::run` over its nodes (broadcast, or one node after another).
fn run_bus(
    r: &Run,
    spec: &BusSpec,
    label: Option<&str>,
    nodes: Option<&[NodeId]>,
    mut progress: impl FnMut(&[Progress]),
) -> Result<Vec<update::NodeResult>, HostError> {
    let mut bus = transport::open(spec)?;
    let nodes: Vec<NodeId> = match nodes {
        Some(n) => n.to_vec(),
        None => {
            let found = vlca_host::client::scan(bus.as_mut(), Duration::from_millis(300))?;
            let n: Vec<NodeId> = found
                .iter()
                .filter_map(|e| NodeId::actuator(e.node))
                .collect();
            if n.is_empty() {
                return Err(HostError::NoNodes { timeout_ms: 300 });
            }
            n
        }
    };
    let old = update::versions(bus.as_mut(), &nodes, Duration::from_millis(500))?;
    if !r.json {
        eprintln!(
            "{}updating node(s) {:?} to {} ({} bytes, {}){}",
            label.map(|l| format!("{l}: ")).unwrap_or_default(),
            nodes.iter().map(|n| n.raw()).collect::<Vec<_>>(),
            vlca_protocol::FwVersion {
                major: r.img.header.fw_version[0],
                minor: r.img.header.fw_version[1],
                patch: r.img.header.fw_version[2],
            },
            r.img.bytes.len(),
            if r.opts.fd { "CAN FD" } else { "classic CAN" },
            if r.sequential {
                ", one node after another"
            } else {
                ""
            }
        );
    }
    let mut results: Vec<update::NodeResult> = Vec::new();
    let groups: Vec<Vec<usize>> = if r.sequential {
        (0..nodes.len()).map(|i| vec![i]).collect()
    } else {
        vec![(0..nodes.len()).collect()]
    };
    for g in groups {
        if r.stop.load(Ordering::Relaxed) && !results.is_empty() {
            // Interrupted between two nodes (--sequential): the rest were never begun.
            results.extend(g.iter().map(|&i| update::NodeResult {
                id: nodes[i].raw(),
                old_version: old[i].map(|v| v.to_string()),
                new_version: None,
                outcome: Outcome::Interrupted,
                status: None,
                seconds: 0.0,
                blocks_sent: 0,
                blocks: 0,
                resumed_from: 0,
            }));
            continue;
        }
        let ns: Vec<NodeId> = g.iter().map(|&i| nodes[i]).collect();
        let os: Vec<_> = g.iter().map(|&i| old[i]).collect();
        let offset = results.iter().map(|r| r.seconds).fold(0.0, f64::max);
        let res = update::run(
            bus.as_mut(),
            &ns,
            &os,
            r.img,
            &r.opts,
            r.stop,
            &mut progress,
        )?;
        results.extend(res.into_iter().map(|mut r| {
            r.seconds += offset;
            r
        }));
    }
    Ok(results)
}

/// Runs the update over the bus, or over every bus of the map at once: the buses are
/// independent, so each runs in a thread of its own (its own transport and its own
/// `update::run`), and the results are merged, the exit code the worst of them.
pub fn run(ctx: &Ctx, a: &FlashArgs) -> Result<i32> {
    let img = load(a)?;
    if !(a.rate > 0.0 && a.rate.is_finite()) {
        return Err(HostError::Input("--rate must be > 0 frames per second".into()).into());
    }
    let map = &ctx.buses;
    let plans = plan(map, a.node.as_deref().unwrap_or("all"))?;
    let named = !map.is_single_unnamed();
    let r = Run {
        img: &img,
        opts: Options {
            fd: a.fd,
            frames_per_s: a.rate,
            resume: !a.no_resume,
            confirm: a.confirm,
            broadcast: !a.sequential,
            ..Options::default()
        },
        sequential: a.sequential,
        json: ctx.json,
        stop: &ctx.stop,
    };
    // The progress of every bus, drawn together.
    let shown = Mutex::new((
        Lines {
            tty: !ctx.json && std::io::stderr().is_terminal(),
            drawn: 0,
            last: Vec::new(),
        },
        vec![Vec::<(String, Progress)>::new(); plans.len()],
    ));
    let outcomes: Vec<Result<Vec<update::NodeResult>, HostError>> = std::thread::scope(|sc| {
        let handles: Vec<_> = plans
            .iter()
            .enumerate()
            .map(|(slot, p)| {
                let (r, shown) = (&r, &shown);
                let spec = &map.buses[p.bus].spec;
                let label = named.then(|| map.label(p.bus));
                sc.spawn(move || {
                    run_bus(r, spec, label, p.nodes.as_deref(), |prog| {
                        let mut g = shown.lock().unwrap_or_else(|e| e.into_inner());
                        let (lines, slots) = &mut *g;
                        slots[slot] = prog
                            .iter()
                            .map(|q| {
                                let t = Target {
                                    bus: p.bus,
                                    node: NodeId::actuator(q.id).unwrap_or(NodeId::BROADCAST),
                                };
                                (map.address(t), *q)
                            })
                            .collect();
                        let all: Vec<(String, Progress)> = slots.concat();
                        lines.show(&all);
                    })
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join().unwrap_or_else(|_| {
                    Err(HostError::Protocol("a bus's update thread failed".into()))
                })
            })
            .collect()
    });
    let mut results: Vec<(usize, update::NodeResult)> = Vec::new();
    let mut errors: Vec<(usize, HostError)> = Vec::new();
    for (p, o) in plans.iter().zip(outcomes) {
        match o {
            Ok(rs) => results.extend(rs.into_iter().map(|r| (p.bus, r))),
            Err(e) => errors.push((p.bus, e)),
        }
    }
    // One bus (or every bus) failed before any result: the error as a single bus has it.
    if results.is_empty() && !errors.is_empty() {
        let (b, e) = errors.remove(0);
        return Err(e.on_bus(named.then(|| map.label(b))).into());
    }
    let node_results: Vec<update::NodeResult> = results.iter().map(|(_, r)| r.clone()).collect();
    let mut code = update::exit_code(&node_results);
    if code == exit::OK {
        if let Some((_, e)) = errors.first() {
            code = e.exit_code();
        }
    }
    if ctx.json {
        let nodes: Vec<serde_json::Value> = results
            .iter()
            .map(|(b, r)| {
                let mut v = serde_json::to_value(r).unwrap_or_default();
                if let (true, Some(o)) = (named, v.as_object_mut()) {
                    o.insert("bus".into(), map.label(*b).into());
                }
                v
            })
            .collect();
        let mut out = serde_json::json!({ "nodes": nodes, "exit_code": code });
        if !errors.is_empty() {
            out["errors"] = errors
                .iter()
                .map(|(b, e)| {
                    serde_json::json!({
                        "bus": map.label(*b),
                        "code": e.exit_code(),
                        "message": e.to_string(),
                    })
                })
                .collect();
        }
        print_json(&out);
    } else {
        for (b, r) in &results {
            let label = map.address(Target {
                bus: *b,
                node: NodeId::actuator(r.id).unwrap_or(NodeId::BROADCAST),
            });
            println!(
                "node {:>2}: {:?} {} -> {} in {:.2} s{}{}",
                label,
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
        for (b, e) in &errors {
            eprintln!("error: bus {}: {e}", map.label(*b));
        }
    }
    Ok(code)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(args: &[&str]) -> BusMap {
        let a: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        BusMap::from_args(&a, None).unwrap()
    }

    fn n(i: u8) -> NodeId {
        NodeId::actuator(i).unwrap()
    }

    #[test]
    fn node_lists_resolve_per_bus() {
        let three = map(&["a=iceoryx2:a", "b=iceoryx2:b", "c=iceoryx2:c"]);
        let all = plan(&three, "all").unwrap();
        assert_eq!(all.len(), 3);
        assert!(all.iter().all(|p| p.nodes.is_none()));
        let some = plan(&three, "c/2, a/1,a/3,b/all").unwrap();
        assert_eq!(
            some,
            [
                BusPlan {
                    bus: 0,
                    nodes: Some(vec![n(1), n(3)])
                },
                BusPlan {
                    bus: 1,
                    nodes: None
                },
                BusPlan {
                    bus: 2,
                    nodes: Some(vec![n(2)])
                },
            ]
        );
        // A plain id needs the bus when there are several; a repeat and an empty entry are
        // refused; an unknown bus is named.
        assert!(plan(&three, "2").unwrap_err().to_string().contains("a/2"));
        assert!(plan(&three, "a/1,a/1")
            .unwrap_err()
            .to_string()
            .contains("twice"));
        assert!(plan(&three, "a/1,").is_err());
        assert!(plan(&three, "d/all").unwrap_err().to_string().contains("d"));
        let one = map(&[]);
        assert_eq!(
            plan(&one, "3").unwrap(),
            [BusPlan {
                bus: 0,
                nodes: Some(vec![n(3)])
            }]
        );
        assert!(plan(&one, "16").is_err());
    }
}
