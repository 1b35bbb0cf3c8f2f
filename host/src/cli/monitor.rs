//! `vlca monitor`: decoded live frames, candump-like, or a refreshing per-node table.

use std::time::{Duration, Instant};

use anyhow::Result;
use clap::{Args, ValueEnum};
use vlca_host::client::TelemetryBook;
use vlca_host::error::exit;
use vlca_host::multibus::ThreadedBus;
use vlca_host::record::message_json;
use vlca_host::transport::{Transport, POLL_SLEEP, SPIN_BEFORE_SLEEP};
use vlca_host::HostError;
use vlca_protocol::CanFrame;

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
    #[command(flatten)]
    pub live: super::foxglove::LiveArgs,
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

/// One bus the monitor watches.
struct Watched {
    /// Its name in the candump lines (the spec on the unnamed bus, as before).
    label: String,
    /// Its name in JSON (`None`: the unnamed bus, whose rows stay as they were).
    name: Option<String>,
    bus: Box<dyn Transport>,
    book: TelemetryBook,
}

/// The next frame of any bus, with the bus's index and when it arrived; waits up to `wait`. One
/// bus is waited on directly; several each have their own I/O thread and are polled in turn.
fn next_frame(
    w: &mut [Watched],
    wait: Duration,
) -> Result<Option<(usize, Instant, CanFrame)>, HostError> {
    if let [one] = w {
        let f = one.bus.recv_timeout(wait)?;
        return Ok(f.map(|f| (0, one.bus.rx_stamp().unwrap_or_else(Instant::now), f)));
    }
    let start = Instant::now();
    loop {
        for (i, b) in w.iter_mut().enumerate() {
            if let Some(f) = b.bus.try_recv()? {
                return Ok(Some((i, b.bus.rx_stamp().unwrap_or_else(Instant::now), f)));
            }
        }
        let waited = start.elapsed();
        if waited >= wait {
            return Ok(None);
        }
        if waited < SPIN_BEFORE_SLEEP {
            std::hint::spin_loop();
        } else {
            std::thread::sleep(POLL_SLEEP);
        }
    }
}

/// Runs `vlca monitor` on every bus of the map.
pub fn run(ctx: &Ctx, a: MonitorArgs) -> Result<i32> {
    let map = &ctx.buses;
    let several = map.buses.len() > 1;
    // Before any bus opens: a bad or non-loopback address is a usage error (exit 2).
    let names: Vec<Option<String>> = map.buses.iter().map(|b| b.name.clone()).collect();
    let mut live = a.live.start(&names)?;
    // The live view's parameter requests wait for the loop: wake it often.
    let wait = Duration::from_millis(if live.is_some() { 2 } else { 50 });
    let mut w = Vec::new();
    for (i, entry) in map.buses.iter().enumerate() {
        let raw = vlca_host::transport::open(&entry.spec)
            .map_err(|e| HostError::from(e).on_bus(entry.name.as_deref()))?;
        let bus: Box<dyn Transport> = if several {
            Box::new(ThreadedBus::spawn(raw, map.label(i))?)
        } else {
            raw
        };
        w.push(Watched {
            label: match &entry.name {
                Some(n) => n.clone(),
                None => bus.describe(),
            },
            name: entry.name.clone(),
            bus,
            book: TelemetryBook::default(),
        });
    }
    let start = Instant::now();
    // `--duration` is within `args::MAX_DURATION_S` (the shared parser).
    let end = a.duration.map(|d| start + Duration::from_secs_f64(d));
    let mut last_table = Instant::now();
    while !ctx.stopped() && end.is_none_or(|e| Instant::now() < e) {
        let next = next_frame(&mut w, wait)?;
        if let Some(l) = live.as_mut() {
            if let Some((i, at, f)) = &next {
                l.frame(*i, vlca_host::session::host_ns(*at), f);
            }
            l.poll(&mut |i, f| Ok(w[i].bus.send(f)?))?;
        }
        let Some((i, at, f)) = next else {
            continue;
        };
        w[i].book.update(&f);
        // Seconds since the start on the one host clock, stamped when the frame arrived.
        let t = at.saturating_duration_since(start).as_secs_f64();
        let t_s = t;
        let decoded = message_json(&f);
        if !a.only.is_empty() {
            let name = decoded.as_ref().map(|d| d.1.name).unwrap_or(INVALID);
            if !a.only.iter().any(|o| o == name) {
                continue;
            }
        }
        let bus = &w[i];
        match a.format {
            Format::Candump if ctx.json => {
                let mut v = serde_json::json!({
                    "t_s": t, "id": f.id().raw(), "fd": f.is_fd(), "data": f.data(),
                    "message": decoded.as_ref().map(|d| d.1.name), "fields": decoded.map(|d| d.2),
                });
                if let (Some(n), Some(o)) = (&bus.name, v.as_object_mut()) {
                    o.insert("bus".into(), n.clone().into());
                }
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
                    "({t:>10.6}) {} {:03X}{sep}{hex:<16}  {text}",
                    bus.label,
                    f.id().raw()
                );
            }
            Format::Table => {
                if last_table.elapsed() >= Duration::from_millis(500) {
                    last_table = Instant::now();
                    for b in &w {
                        print_table(ctx, b, t_s);
                    }
                }
            }
        }
    }
    if let Some(l) = live {
        l.stop();
    }
    Ok(exit::OK)
}

/// One bus's rows of the table.
fn print_table(ctx: &Ctx, b: &Watched, t_s: f64) {
    for (n, t) in &b.book.nodes {
        let ids = b.book.instances.get(n);
        if ctx.json {
            let mut v = vlca_host::record::snapshot_json(*n, t, ids, b.book.known(*n));
            // The same clock as the candump lines: seconds since the start.
            if let Some(o) = v.as_object_mut() {
                o.insert("t_s".into(), serde_json::json!(t_s));
                o.insert("bench".into(), b.book.bench.contains(n).into());
                if let Some(name) = &b.name {
                    o.insert("bus".into(), name.clone().into());
                }
            }
            println!("{v}");
        } else {
            let dup = match b.book.duplicate(*n) {
                Some((a, b)) => {
                    format!("  <- DUPLICATE ID: instances 0x{a:04x} and 0x{b:04x}")
                }
                None => String::new(),
            };
            let at = match &b.name {
                Some(name) => format!("{name}/{n}"),
                None => format!("{n:>2}"),
            };
            // The bench configuration reports no force or joint angle: say so in the row.
            let bench = if b.book.bench.contains(n) {
                " bench"
            } else {
                ""
            };
            println!(
                "node {at}{bench} {:<8} fault {:<12} F {:>8.1} N  q {:>7.3} rad  i_q {:>6.2} A  T_w {:>5.1} C  T_h {:>5.1} C{dup}",
                t.status.state.name(), t.status.fault.name(), t.force_n,
                t.joint_pos_rad, t.i_q_a, t.winding_temp_c, t.housing_temp_c
            );
        }
    }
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
