//! `vlca scan`: list nodes, versions and protocol hashes.

use std::time::Duration;

use anyhow::Result;
use clap::Args;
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

/// Runs `vlca scan`.
pub fn run(ctx: &Ctx, a: ScanArgs) -> Result<i32> {
    let mut bus = ctx.open()?;
    let found = vlca_host::client::scan(bus.as_mut(), Duration::from_millis(a.window_ms))?;
    if found.is_empty() {
        return Err(HostError::NoNodes {
            timeout_ms: a.window_ms,
        }
        .into());
    }
    if ctx.json {
        print_json(&serde_json::json!({
            "host_protocol_hash": vlca_protocol::PROTOCOL_HASH,
            "nodes": found,
        }));
    } else {
        println!("node  firmware  protocol hash  instance");
        for n in &found {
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
                "{:>4}  {:<8}  0x{:08x}     {inst}{}{}",
                n.node,
                n.firmware,
                n.protocol_hash,
                if n.hash_matches { "" } else { "  <- MISMATCH" },
                if n.duplicate_id {
                    "  <- DUPLICATE ID"
                } else {
                    ""
                }
            );
        }
    }
    for n in found.iter().filter(|n| n.duplicate_id) {
        eprintln!(
            "error: two nodes answer as node {} (heartbeat instances {:04x?}); give one of them \
             another id before driving either",
            n.node, n.instances
        );
    }
    let bad: Vec<u8> = found
        .iter()
        .filter(|n| !n.hash_matches)
        .map(|n| n.node)
        .collect();
    if !bad.is_empty() {
        eprintln!(
            "warning: nodes {bad:?} speak a different protocol (host 0x{:08x}); update their firmware \
             or the host before driving them",
            vlca_protocol::PROTOCOL_HASH
        );
    }
    if found.iter().any(|n| n.duplicate_id) {
        return Ok(exit::CHECK);
    }
    Ok(exit::OK)
}
