//! `vlca scan`: list nodes, versions and protocol hashes.

use std::time::Duration;

use anyhow::Result;
use clap::Args;
use vlca_host::client::ScanEntry;
use vlca_host::error::exit;
use vlca_host::HostError;

use super::{print_json, Ctx};

/// Arguments of `vlca scan`.
#[derive(Args, Debug, Clone)]
pub struct ScanArgs {
    /// How long to collect answers, ms.
    #[arg(long, default_value_t = 300)]
    pub window_ms: u64,
}

/// Runs `vlca scan`: every bus of the map at once, one thread per bus.
pub fn run(ctx: &Ctx, a: ScanArgs) -> Result<i32> {
    let map = &ctx.buses;
    let window = Duration::from_millis(a.window_ms);
    let results: Vec<Result<Vec<ScanEntry>, HostError>> = std::thread::scope(|sc| {
        let handles: Vec<_> = map
            .buses
            .iter()
            .map(|b| {
                sc.spawn(move || {
                    let mut bus = vlca_host::transport::open(&b.spec)?;
                    vlca_host::client::scan(bus.as_mut(), window)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(HostError::Check("the scan thread failed".into())))
            })
            .collect()
    });
    let mut per_bus = Vec::new();
    for (i, r) in results.into_iter().enumerate() {
        let found = r.map_err(|e| e.on_bus(map.buses[i].name.as_deref()))?;
        per_bus.push((i, found));
    }
    let named = !map.is_single_unnamed();
    let label = |i: usize| map.label(i).to_string();
    // A bus where nothing answered is an error (exit 5), named when there are several; what
    // the other buses answered goes to stderr, so stdout holds only the error.
    if let Some((i, _)) = per_bus.iter().find(|(_, f)| f.is_empty()) {
        if named {
            for (j, f) in &per_bus {
                eprintln!("bus {}: {} node(s) answered", label(*j), f.len());
            }
        }
        return Err(HostError::NoNodes {
            timeout_ms: a.window_ms,
        }
        .on_bus(map.buses[*i].name.as_deref())
        .into());
    }
    if ctx.json {
        let nodes: Vec<serde_json::Value> = per_bus
            .iter()
            .flat_map(|(i, found)| {
                found.iter().map(move |n| {
                    let mut v = serde_json::to_value(n).unwrap_or_default();
                    if let (true, Some(o)) = (named, v.as_object_mut()) {
                        o.insert("bus".into(), label(*i).into());
                    }
                    v
                })
            })
            .collect();
        print_json(&serde_json::json!({
            "host_protocol_hash": vlca_protocol::PROTOCOL_HASH,
            "nodes": nodes,
        }));
    } else {
        println!(
            "{}node  firmware  protocol hash  instance  config",
            if named { "bus       " } else { "" }
        );
        for (i, found) in &per_bus {
            for n in found {
                let inst = if n.instances.is_empty() {
                    "-".to_string()
                } else {
                    n.instances
                        .iter()
                        .map(|i| format!("0x{i:04x}"))
                        .collect::<Vec<_>>()
                        .join(",")
                };
                println!(
                    "{}{:>4}  {:<8}  0x{:08x}     {inst:<8}  {}{}{}",
                    if named {
                        format!("{:<10}", label(*i))
                    } else {
                        String::new()
                    },
                    n.node,
                    n.firmware,
                    n.protocol_hash,
                    // The bench configuration (only the motor's sensors wired) is named; an
                    // actuator with every sensor says so too.
                    if n.bench { "bench" } else { "full" },
                    if n.hash_matches { "" } else { "  <- MISMATCH" },
                    if n.duplicate_id {
                        "  <- DUPLICATE ID"
                    } else {
                        ""
                    }
                );
            }
        }
    }
    let on = |i: usize| {
        if named {
            format!(" on bus {}", label(i))
        } else {
            String::new()
        }
    };
    for (i, found) in &per_bus {
        for n in found.iter().filter(|n| n.duplicate_id) {
            eprintln!(
                "error: two nodes answer as node {}{} (heartbeat instances {:04x?}); give one of \
                 them another id before driving either",
                n.node,
                on(*i),
                n.instances
            );
        }
        let bad: Vec<u8> = found
            .iter()
            .filter(|n| !n.hash_matches)
            .map(|n| n.node)
            .collect();
        if !bad.is_empty() {
            eprintln!(
                "warning: nodes {bad:?}{} speak a different protocol (host 0x{:08x}); update their \
                 firmware or the host before driving them",
                on(*i),
                vlca_protocol::PROTOCOL_HASH
            );
        }
    }
    if per_bus
        .iter()
        .any(|(_, f)| f.iter().any(|n| n.duplicate_id))
    {
        return Ok(exit::CHECK);
    }
    Ok(exit::OK)
}
