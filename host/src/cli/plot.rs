//! `vlca plot`: time series from an MCAP recording to PNG.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use vlca_host::error::exit;
use vlca_host::plot::{panels_png, Panel, Series};
use vlca_host::record::{self, OnCorrupt};
use vlca_host::HostError;

use super::{print_json, Ctx};

/// Arguments of `vlca plot`.
#[derive(Args, Debug, Clone)]
pub struct PlotArgs {
    /// The MCAP recording.
    pub file: PathBuf,
    /// Topic to plot.
    #[arg(long, default_value = "/vlca/node1/TelemetrySnapshot")]
    pub topic: String,
    /// Numeric fields of the topic's JSON messages (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "force_n")]
    pub field: Vec<String>,
    /// Output PNG (overwritten if it exists: a plot is redrawn from its recording).
    #[arg(long, short, default_value = "out/plot.png")]
    pub out: PathBuf,
    /// Skip chunks with a bad CRC (reported) instead of refusing the file.
    #[arg(long)]
    pub skip_corrupt: bool,
}

/// Runs `vlca plot`.
pub fn run(ctx: &Ctx, a: PlotArgs) -> Result<i32> {
    let on_corrupt = if a.skip_corrupt {
        OnCorrupt::Skip
    } else {
        OnCorrupt::Refuse
    };
    let read = record::read_topic(&a.file, &a.topic, on_corrupt)?;
    read.warn(&a.file);
    let msgs = &read.value;
    if msgs.is_empty() {
        return Err(HostError::file(&a.file, format!("no messages on topic `{}`", a.topic)).into());
    }
    let t0 = msgs[0].0;
    // Null means "not received yet" (or not a number): such samples are left out, so a plot
    // never starts at an invented 0.
    let series: Vec<Series> = a
        .field
        .iter()
        .map(|f| Series {
            name: f.clone(),
            points: msgs
                .iter()
                .filter_map(|(t, v)| {
                    v[f.as_str()]
                        .as_f64()
                        .map(|y| (record::seconds_since(t0, *t), y))
                })
                .collect(),
        })
        .collect();
    if let Some(empty) = series.iter().find(|s| s.points.is_empty()) {
        return Err(HostError::file(
            &a.file,
            format!("field `{}` is not a number on `{}`", empty.name, a.topic),
        )
        .into());
    }
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| HostError::file(dir, e))?;
    }
    // One panel per unit: quantities in different units never share an axis.
    let mut panels: Vec<(Option<String>, Panel)> = Vec::new();
    for s in series.iter().cloned() {
        let unit = record::field_unit(&a.topic, &s.name);
        match panels.iter_mut().find(|(u, _)| *u == unit) {
            Some((_, p)) => p.series.push(s),
            None => panels.push((
                unit.clone(),
                Panel {
                    y_label: String::new(),
                    series: vec![s],
                },
            )),
        }
    }
    let panels: Vec<Panel> = panels
        .into_iter()
        .map(|(unit, mut p)| {
            let names: Vec<&str> = p.series.iter().map(|s| s.name.as_str()).collect();
            p.y_label = match unit {
                Some(u) => format!("{} [{u}]", names.join(", ")),
                None => names.join(", "),
            };
            p
        })
        .collect();
    panels_png(&a.out, &a.topic, "time [s]", &panels)?;
    if ctx.json {
        print_json(&serde_json::json!({
            "png": a.out,
            "points": series.iter().map(|s| s.points.len()).sum::<usize>(),
            "points_per_field": series.iter().map(|s| (s.name.clone(), s.points.len())).collect::<std::collections::BTreeMap<_, _>>(),
            "damage": read.damage,
        }));
    } else {
        println!("wrote {}", a.out.display());
    }
    Ok(exit::OK)
}
