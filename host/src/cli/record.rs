//! `vlca record`: the bus to MCAP.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use vlca_host::error::exit;
use vlca_host::multibus::MultiSession;
use vlca_host::record::{self, OnCorrupt, Overwrite, Recorder};
use vlca_host::session::unix_ns;

use super::{print_json, Ctx};

/// Arguments of `vlca record`.
#[derive(Args, Debug, Clone)]
pub struct RecordArgs {
    /// Output MCAP file (refused if it exists, unless --force).
    #[arg(long, short, default_value = "out/record.mcap")]
    pub out: PathBuf,
    /// Stop after this many seconds (default: Ctrl-C, SIGTERM or SIGHUP).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Overwrite the output file if it exists.
    #[arg(long, alias = "overwrite")]
    pub force: bool,
}

/// Runs `vlca record`: every bus of the map into one file, each bus's topics under its name
/// (`/vlca/<bus>/...`; the unnamed bus keeps `/vlca/...`).
pub fn run(ctx: &Ctx, a: RecordArgs) -> Result<i32> {
    let overwrite = if a.force {
        Overwrite::Allow
    } else {
        Overwrite::Refuse
    };
    let rec = Recorder::create_new(&a.out, &ctx.buses.to_string(), overwrite)?;
    // Every bus of the map, each on its own thread when there are several, into one file.
    let all: Vec<(usize, Vec<vlca_protocol::NodeId>)> = (0..ctx.buses.buses.len())
        .map(|i| (i, Vec::new()))
        .collect();
    let mut ms = MultiSession::open(&ctx.buses, &all, Some(&rec))?;
    let mut rec = rec;
    let pb = if ctx.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner()
    };
    pb.set_style(
        ProgressStyle::with_template("{spinner} {elapsed} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    let start = Instant::now();
    let end = a
        .duration
        .map(|d| start + Duration::from_secs_f64(d.max(0.0)));
    let mut ticks = 0u64;
    while !ctx.stopped() && end.is_none_or(|e| Instant::now() < e) {
        ms.listen(Duration::from_millis(20))?;
        // A quiet bus still gets its last messages onto the disk within a chunk span.
        rec.flush_due(unix_ns())?;
        ticks += 1;
        if ticks.is_multiple_of(10) {
            let rx: u64 = ms.buses.iter().map(|b| b.session.rx_frames).sum();
            pb.set_message(format!("{rx} frames -> {}", a.out.display()));
            pb.tick();
        }
    }
    pb.finish_and_clear();
    // What arrived before the end but is still queued (a busy map outruns the JSON encoding)
    // goes into the file too.
    let ended = Instant::now();
    ms.each(|b| b.session.poll_until(ended))?;
    let lost: u64 = ms.buses.iter().map(|b| b.session.bus.lost_frames()).sum();
    ms.finish()?;
    rec.finish()?;
    let info = record::inspect(&a.out, OnCorrupt::Refuse)?;
    if ctx.json {
        print_json(&serde_json::json!({"file": a.out, "info": info, "frames_lost": lost}));
    } else {
        println!(
            "recorded {} messages on {} topics to {} ({} frames lost)",
            info.messages,
            info.topics.len(),
            a.out.display(),
            lost
        );
    }
    Ok(exit::OK)
}
