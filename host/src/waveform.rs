//! Setpoint waveforms for `vlca stream` and `vlca sysid`.

use std::f64::consts::PI;
use std::path::Path;
use std::str::FromStr;

use crate::error::{HostError, Result};

/// A setpoint as a function of time (seconds from the start of the stream).
#[derive(Clone, Debug, PartialEq)]
pub enum Waveform {
    /// `offset` before `at_s`, `offset + amplitude` after.
    Step {
        /// Step time, s.
        at_s: f64,
        /// Height.
        amplitude: f64,
        /// Base value.
        offset: f64,
    },
    /// Linear from `from` to `to` over `duration_s`, then holds `to`.
    Ramp {
        /// Start value.
        from: f64,
        /// End value.
        to: f64,
        /// Ramp time, s.
        duration_s: f64,
    },
    /// `offset + amplitude sin(2 pi f t)`.
    Sine {
        /// Amplitude.
        amplitude: f64,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Offset.
        offset: f64,
    },
    /// Exponential chirp from `f0_hz` to `f1_hz` over `duration_s` (phase-continuous), then 0.
    Chirp {
        /// Amplitude.
        amplitude: f64,
        /// Start frequency, Hz.
        f0_hz: f64,
        /// End frequency, Hz.
        f1_hz: f64,
        /// Sweep time, s.
        duration_s: f64,
        /// Offset.
        offset: f64,
    },
    /// `offset +- amplitude` square wave.
    Square {
        /// Amplitude.
        amplitude: f64,
        /// Frequency, Hz.
        freq_hz: f64,
        /// Offset.
        offset: f64,
    },
    /// Piecewise-linear samples (time s, value), for CSV and MCAP input; holds the last value.
    Samples(Vec<(f64, f64)>),
}

impl Waveform {
    /// The value at `t_s`.
    pub fn value(&self, t_s: f64) -> f64 {
        match self {
            Waveform::Step {
                at_s,
                amplitude,
                offset,
            } => offset + if t_s >= *at_s { *amplitude } else { 0.0 },
            Waveform::Ramp {
                from,
                to,
                duration_s,
            } => {
                let a = if *duration_s > 0.0 {
                    (t_s / duration_s).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                from + (to - from) * a
            }
            Waveform::Sine {
                amplitude,
                freq_hz,
                offset,
            } => offset + amplitude * (2.0 * PI * freq_hz * t_s).sin(),
            Waveform::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
                duration_s,
                offset,
            } => {
                if t_s > *duration_s || t_s < 0.0 {
                    return *offset;
                }
                offset + amplitude * chirp_phase(*f0_hz, *f1_hz, *duration_s, t_s).sin()
            }
            Waveform::Square {
                amplitude,
                freq_hz,
                offset,
            } => {
                let s = (2.0 * PI * freq_hz * t_s).sin();
                offset + if s >= 0.0 { *amplitude } else { -amplitude }
            }
            Waveform::Samples(pts) => interpolate(pts, t_s),
        }
    }

    /// The natural length of the waveform, if it has one.
    pub fn natural_duration_s(&self) -> Option<f64> {
        match self {
            Waveform::Chirp { duration_s, .. } | Waveform::Ramp { duration_s, .. } => {
                Some(*duration_s)
            }
            Waveform::Samples(p) => p.last().map(|l| l.0),
            _ => None,
        }
    }
}

/// Phase of an exponential chirp at `t`: `2 pi f0 T / ln(k) (k^(t/T) - 1)`, `k = f1/f0`.
pub fn chirp_phase(f0: f64, f1: f64, duration: f64, t: f64) -> f64 {
    let k = f1 / f0;
    if (k - 1.0).abs() < 1e-9 {
        return 2.0 * PI * f0 * t;
    }
    2.0 * PI * f0 * duration / k.ln() * (k.powf(t / duration) - 1.0)
}

fn interpolate(pts: &[(f64, f64)], t: f64) -> f64 {
    match pts {
        [] => 0.0,
        [only] => only.1,
        _ => {
            let i = pts.partition_point(|p| p.0 <= t);
            if i == 0 {
                return pts[0].1;
            }
            if i >= pts.len() {
                return pts[pts.len() - 1].1;
            }
            let (a, b) = (pts[i - 1], pts[i]);
            let w = if b.0 > a.0 {
                (t - a.0) / (b.0 - a.0)
            } else {
                1.0
            };
            a.1 + (b.1 - a.1) * w
        }
    }
}

/// Largest waveform CSV read: about a million rows, far more than a setpoint stream needs, and
/// a bound on what a wrong path (a log file, a disk image) can make `stream` load.
pub const MAX_CSV_BYTES: u64 = 64 * 1024 * 1024;

/// Reads `time_s,value` rows (a header line and `#` comments are skipped). Only a regular file
/// of at most [`MAX_CSV_BYTES`] is read.
pub fn from_csv(path: &Path) -> Result<Waveform> {
    use std::io::Read;
    let (file, len) = crate::record::open_regular(path)?;
    if len > MAX_CSV_BYTES {
        return Err(HostError::file(
            path,
            format!("{len} bytes; a waveform CSV is at most {MAX_CSV_BYTES} bytes"),
        ));
    }
    let mut text = String::new();
    file.take(MAX_CSV_BYTES)
        .read_to_string(&mut text)
        .map_err(|e| HostError::file(path, e))?;
    let mut pts = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut it = line.split(',').map(str::trim);
        let (Some(a), Some(b)) = (it.next(), it.next()) else {
            return Err(HostError::file(
                path,
                format!("line {}: need `time_s,value`", n + 1),
            ));
        };
        match (a.parse::<f64>(), b.parse::<f64>()) {
            (Ok(t), Ok(v)) if t.is_finite() && v.is_finite() => pts.push((t, v)),
            _ if pts.is_empty() && n == 0 => continue, // header
            _ => {
                return Err(HostError::file(
                    path,
                    format!("line {}: `{line}` is not two numbers", n + 1),
                ))
            }
        }
    }
    if pts.is_empty() {
        return Err(HostError::file(path, "no samples"));
    }
    if pts.windows(2).any(|w| w[1].0 < w[0].0) {
        return Err(HostError::file(path, "time column must not decrease"));
    }
    Ok(Waveform::Samples(pts))
}

/// Reads a waveform from a recording: field `field` of topic `topic`, time from the first
/// message. A truncated recording gives what it recovered, with a warning on stderr; a
/// corrupted chunk is refused (no corrupted value is streamed to a node).
pub fn from_mcap(path: &Path, topic: &str, field: &str) -> Result<Waveform> {
    let read = crate::record::read_topic(path, topic, crate::record::OnCorrupt::Refuse)?;
    read.warn(path);
    let msgs = read.value;
    let t0 = msgs.first().map(|m| m.0).unwrap_or(0);
    let pts: Vec<(f64, f64)> = msgs
        .iter()
        .filter_map(|(t, v)| {
            v[field]
                .as_f64()
                .map(|x| (crate::record::seconds_since(t0, *t), x))
        })
        .collect();
    // A recording's log times may go backwards (clock steps, a crafted file): the samples are
    // interpolated in time order.
    if pts.windows(2).any(|w| w[1].0 < w[0].0) {
        return Err(HostError::file(
            path,
            format!("log times on topic `{topic}` go backwards"),
        ));
    }
    if pts.is_empty() {
        return Err(HostError::file(
            path,
            format!("no numeric field `{field}` on topic `{topic}`"),
        ));
    }
    Ok(Waveform::Samples(pts))
}

impl FromStr for Waveform {
    type Err = HostError;

    /// `step:AMP[:AT_S[:OFFSET]]`, `ramp:FROM:TO:DURATION_S`, `sine:AMP:FREQ_HZ[:OFFSET]`,
    /// `chirp:AMP:F0_HZ:F1_HZ:DURATION_S[:OFFSET]`, `square:AMP:FREQ_HZ[:OFFSET]`.
    fn from_str(s: &str) -> Result<Self> {
        let mut parts = s.split(':');
        let kind = parts.next().unwrap_or("");
        let nums: std::result::Result<Vec<f64>, _> = parts.map(str::parse::<f64>).collect();
        let bad = || {
            HostError::Input(format!(
                "bad waveform `{s}`: use step:AMP[:AT_S[:OFFSET]], ramp:FROM:TO:DURATION_S, \
                 sine:AMP:FREQ_HZ[:OFFSET], chirp:AMP:F0_HZ:F1_HZ:DURATION_S[:OFFSET] or \
                 square:AMP:FREQ_HZ[:OFFSET]"
            ))
        };
        let n = nums.map_err(|_| bad())?;
        if n.iter().any(|x| !x.is_finite()) {
            return Err(bad());
        }
        let opt = |i: usize| n.get(i).copied().unwrap_or(0.0);
        let w = match (kind, n.len()) {
            ("step", 1..=3) => Waveform::Step {
                amplitude: n[0],
                at_s: opt(1),
                offset: opt(2),
            },
            ("ramp", 3) => Waveform::Ramp {
                from: n[0],
                to: n[1],
                duration_s: n[2],
            },
            ("sine", 2..=3) => Waveform::Sine {
                amplitude: n[0],
                freq_hz: n[1],
                offset: opt(2),
            },
            ("chirp", 4..=5) if n[1] > 0.0 && n[2] > 0.0 && n[3] > 0.0 => Waveform::Chirp {
                amplitude: n[0],
                f0_hz: n[1],
                f1_hz: n[2],
                duration_s: n[3],
                offset: opt(4),
            },
            ("square", 2..=3) => Waveform::Square {
                amplitude: n[0],
                freq_hz: n[1],
                offset: opt(2),
            },
            _ => return Err(bad()),
        };
        Ok(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_evaluates() {
        let s: Waveform = "step:2:0.5:1".parse().unwrap();
        assert_eq!(s.value(0.4), 1.0);
        assert_eq!(s.value(0.6), 3.0);
        let r: Waveform = "ramp:1:25:0.1".parse().unwrap();
        assert!((r.value(0.05) - 13.0).abs() < 1e-9);
        assert_eq!(r.value(1.0), 25.0);
        let q: Waveform = "square:1:1".parse().unwrap();
        assert_eq!(q.value(0.25), 1.0);
        assert_eq!(q.value(0.75), -1.0);
        for bad in [
            "",
            "sine",
            "sine:1",
            "chirp:1:0:10:1",
            "step:x",
            "ramp:1:2",
            "sine:nan:1",
        ] {
            assert!(bad.parse::<Waveform>().is_err(), "{bad}");
        }
    }

    #[test]
    fn chirp_frequency_sweeps_exponentially() {
        // Instantaneous frequency = dphase/dt / 2 pi.
        let (f0, f1, d) = (1.0, 100.0, 10.0);
        let f_at = |t: f64| {
            let h = 1e-6;
            (chirp_phase(f0, f1, d, t + h) - chirp_phase(f0, f1, d, t - h)) / (2.0 * h) / (2.0 * PI)
        };
        assert!((f_at(0.0) - 1.0).abs() < 1e-3);
        assert!((f_at(5.0) - 10.0).abs() < 1e-2);
        assert!((f_at(10.0) - 100.0).abs() < 1e-1);
    }

    #[test]
    fn csv_reads_and_interpolates() {
        let p = std::env::temp_dir().join(format!("vlca-wf-{}.csv", std::process::id()));
        std::fs::write(&p, "time_s,force_n\n0,0\n1,10\n# c\n2,0\n").unwrap();
        let w = from_csv(&p).unwrap();
        assert!((w.value(0.5) - 5.0).abs() < 1e-12);
        assert_eq!(w.value(5.0), 0.0);
        std::fs::write(&p, "0,0\n1,x\n").unwrap();
        assert!(matches!(from_csv(&p), Err(HostError::File { .. })));
        std::fs::remove_file(&p).ok();
    }
}
