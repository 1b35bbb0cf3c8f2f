//! `vlca monitor`: decoded live frames, candump-like, or a refreshing per-node table.

use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, ValueEnum};
use vlca_host::error::exit;
use vlca_host::record::message_json;
use vlca_host::session::Session;

use super::Ctx;

/// Output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// One line per frame: time, id, data, decoded fields.
    Candump,
    /// One line per node every 0.5 s: state, force, position, temperature.
    Table,
}

/// Arguments of `vlca monitor`.
#[derive(Args, Debug, Clone)]
pub struct MonitorArgs {
    /// Output format.
    #[arg(long, value_enum, default_value = "candump")]
    pub format: Format,
    /// Stop after this many seconds (default: Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Show only frames of these message types (e.g. Telemetry,ParamAck).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

/// Runs `vlca monitor`.
pub fn run(ctx: &Ctx, a: MonitorArgs) -> Result<i32> {
    let mut s = Session::new(ctx.open()?, None);
    let start = Instant::now();
    let end = a
        .duration
        .map(|d| start + Duration::from_secs_f64(d.max(0.0)));
    let mut last_table = Instant::now();
    let bus = s.bus.describe();
    while !ctx.stopped() && end.is_none_or(|e| Instant::now() < e) {
        let Some(f) = s.bus.recv_timeout(Duration::from_millis(50))? else {
            continue;
        };
        s.book.update(&f);
        let t = start.elapsed().as_secs_f64();
        let decoded = message_json(&f);
        if !a.only.is_empty() {
            let name = decoded.as_ref().map(|d| d.1.name).unwrap_or("invalid");
            if !a.only.iter().any(|o| o == name) {
                continue;
            }
        }
        match a.format {
            Format::Candump if ctx.json => {
                let v = serde_json::json!({
                    "t_s": t, "id": f.id().raw(), "fd": f.is_fd(), "data": f.data(),
                    "message": decoded.as_ref().map(|d| d.1.name), "fields": decoded.map(|d| d.2),
                });
                println!("{v}");
            }
            Format::Candump => {
                let hex: String = f.data().iter().map(|b| format!("{b:02X}")).collect();
                let sep = if f.is_fd() { "##" } else { "#" };
                let text = match decoded {
                    Some((_, def, v)) => format!("{} {}", def.name, v),
                    None => "(not a protocol message)".to_string(),
                };
                println!(
                    "({t:>10.6}) {bus} {:03X}{sep}{hex:<16}  {text}",
                    f.id().raw()
                );
            }
            Format::Table => {
                if last_table.elapsed() >= Duration::from_millis(500) {
                    last_table = Instant::now();
                    for (n, t) in &s.book.nodes {
                        let ids = s.book.instances.get(n);
                        if ctx.json {
                            println!(
                                "{}",
                                vlca_host::record::snapshot_json(*n, t, ids, s.book.known(*n))
                            );
                        } else {
                            let dup = match s.book.duplicate(*n) {
                                Some((a, b)) => {
                                    format!("  <- DUPLICATE ID: instances 0x{a:04x} and 0x{b:04x}")
                                }
                                None => String::new(),
                            };
                            println!(
                                "node {n:>2} {:<8} fault {:<12} F {:>8.1} N  q {:>7.3} rad  i_q {:>6.2} A  T_w {:>5.1} C  T_h {:>5.1} C{dup}",
                                t.status.state.name(), t.status.fault.name(), t.force_n,
                                t.joint_pos_rad, t.i_q_a, t.winding_temp_c, t.housing_temp_c
                            );
                        }
                    }
                }
            }
        }
    }
    Ok(exit::OK)
}
