//! `vlca record`: the bus to MCAP.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Result;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use vlca_host::error::exit;
use vlca_host::record::{self, OnCorrupt, Overwrite, Recorder};
use vlca_host::session::{unix_ns, Session};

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

/// Runs `vlca record`.
pub fn run(ctx: &Ctx, a: RecordArgs) -> Result<i32> {
    let overwrite = if a.force {
        Overwrite::Allow
    } else {
        Overwrite::Refuse
    };
    let rec = Recorder::create_new(&a.out, &ctx.bus.to_string(), overwrite)?;
    let mut s = Session::new(ctx.open()?, Some(rec));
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
        s.listen(Duration::from_millis(20))?;
        // A quiet bus still gets its last messages onto the disk within a chunk span.
        if let Some(r) = s.recorder.as_mut() {
            r.flush_due(unix_ns())?;
        }
        ticks += 1;
        if ticks.is_multiple_of(10) {
            pb.set_message(format!("{} frames -> {}", s.rx_frames, a.out.display()));
            pb.tick();
        }
    }
    pb.finish_and_clear();
    let lost = s.bus.lost_frames();
    s.finish()?;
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
