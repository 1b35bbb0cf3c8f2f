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
    /// Show only frames of these message types (e.g. Telemetry,ParamAck); the names are the
    /// protocol's message names (`vlca.MESSAGES` in Python), `invalid` for frames that are not
    /// protocol messages.
    #[arg(long, value_delimiter = ',', value_parser = message_names())]
    pub only: Vec<String>,
}

/// Frames that no protocol message decodes, for `--only`.
const INVALID: &str = "invalid";

/// The parser of `--only`: a protocol message name or [`INVALID`]; anything else is refused
/// (exit 2) with the list of valid names.
fn message_names() -> clap::builder::PossibleValuesParser {
    let names = vlca_protocol::MessageKind::ALL
        .iter()
        .map(|k| k.def().name)
        .chain([INVALID]);
    clap::builder::PossibleValuesParser::new(names)
}

/// Runs `vlca monitor`.
pub fn run(ctx: &Ctx, a: MonitorArgs) -> Result<i32> {
    let mut s = Session::new(ctx.open()?, None);
    let start = Instant::now();
    // `--duration` is within `args::MAX_DURATION_S` (the shared parser).
    let end = a.duration.map(|d| start + Duration::from_secs_f64(d));
    let mut last_table = Instant::now();
    let bus = s.bus.describe();
    while !ctx.stopped() && end.is_none_or(|e| Instant::now() < e) {
        let Some(f) = s.bus.recv_timeout(Duration::from_millis(50))? else {
            continue;
        };
        s.book.update(&f);
        let t = start.elapsed().as_secs_f64();
        let t_s = t;
        let decoded = message_json(&f);
        if !a.only.is_empty() {
            let name = decoded.as_ref().map(|d| d.1.name).unwrap_or(INVALID);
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
                            let mut v =
                                vlca_host::record::snapshot_json(*n, t, ids, s.book.known(*n));
                            // The same clock as the candump lines: seconds since the start.
                            if let Some(o) = v.as_object_mut() {
                                o.insert("t_s".into(), serde_json::json!(t_s));
                            }
                            println!("{v}");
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

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: MonitorArgs,
    }

    #[test]
    fn only_takes_the_protocols_message_names() {
        let cli = Cli::try_parse_from(["vlca", "--only", "Telemetry,ParamAck,invalid"]).unwrap();
        assert_eq!(cli.a.only, ["Telemetry", "ParamAck", "invalid"]);
        let e = Cli::try_parse_from(["vlca", "--only", "Telemetry,Bogus"])
            .err()
            .expect("Bogus accepted");
        assert_eq!(e.exit_code(), 2);
        let text = e.to_string();
        assert!(
            text.contains("Bogus") && text.contains("ForceSetpoint"),
            "{text}"
        );
    }
}
