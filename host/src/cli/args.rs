//! The shared checks of the command line's numbers and names, so that a bad value is refused up
//! front with exit 2 (`exit::USAGE`) and a message that names the option and its accepted range,
//! never a panic, an abort or a silent acceptance.
//!
//! - Every subcommand's `--duration` and `--speed` get the one parser each ([`duration_s`],
//!   [`speed`]) from [`command`], which walks the whole command tree: a new subcommand with a
//!   `duration` or `speed` argument is covered without remembering to. Negative numbers reach
//!   the parser (so `--duration -1` is refused by range, not as an unknown flag).
//! - [`check`] runs after parsing and before any bus is opened: the iceoryx2 prefix and bus name
//!   (from `--prefix` or `VLCA_BUS_PREFIX`) must make a valid service name.

use clap::CommandFactory;
use vlca_host::transport::iceoryx::{self, check_name_part, check_service_name};
use vlca_host::transport::BusSpec;
use vlca_host::HostError;

use super::Cli;

/// Longest `--duration` of any command, s: 10^6 s is 11.6 days, far beyond any run or
/// recording, yet small enough that every time computed from it stays exact to the microsecond
/// and fits a `std::time::Duration`.
pub const MAX_DURATION_S: f64 = 1.0e6;
/// Slowest `--speed` (simulated or replayed seconds per wall second): at 0.001 one second of a
/// recording takes 17 minutes.
pub const MIN_SPEED: f64 = 1.0e-3;
/// Fastest `--speed`: 1000 times real time is far more than the simulator can serve.
pub const MAX_SPEED: f64 = 1.0e3;
/// Lowest and highest `vlca stream --rate-hz`, Hz (10 kHz: ten times the nodes' 1 kHz force
/// loop; faster commands only fill the bus).
pub const RATE_HZ: (f64, f64) = (1.0, 10_000.0);
/// Most cycles one `vlca stream` runs (duration times rate): 10^7 cycles are 2.8 h at 1 kHz or
/// 1000 s at 10 kHz. The pacer keeps one lateness sample (8 bytes) per cycle for its jitter
/// statistics, so this bounds that memory to 80 MB (160 MB while the quantiles are sorted).
pub const MAX_STREAM_CYCLES: f64 = 1.0e7;

fn number(text: &str, unit: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .map_err(|_| format!("`{text}` is not a number of {unit}"))
}

/// `v` for a message: plain when moderate, else in exponent form (1e300, not 301 digits).
fn shown(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-3..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Checks a duration in seconds: finite, `0 < d <= MAX_DURATION_S`.
pub fn check_duration(d: f64) -> Result<f64, String> {
    if d > 0.0 && d <= MAX_DURATION_S {
        Ok(d)
    } else {
        Err(format!(
            "{} s is outside the accepted range: more than 0 and at most {MAX_DURATION_S:e} s",
            shown(d)
        ))
    }
}

/// The parser of every `--duration`, s.
pub fn duration_s(text: &str) -> Result<f64, String> {
    check_duration(number(text, "seconds")?)
}

/// The parser of every `--speed`: `MIN_SPEED..=MAX_SPEED`.
pub fn speed(text: &str) -> Result<f64, String> {
    let v = number(text, "times real time")?;
    if (MIN_SPEED..=MAX_SPEED).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{} is outside the accepted range {MIN_SPEED}..={MAX_SPEED} (times real time)",
            shown(v)
        ))
    }
}

/// The parser of `vlca stream --rate-hz`: `RATE_HZ`.
pub fn rate_hz(text: &str) -> Result<f64, String> {
    let v = number(text, "hertz")?;
    if (RATE_HZ.0..=RATE_HZ.1).contains(&v) {
        Ok(v)
    } else {
        Err(format!(
            "{} Hz is outside the accepted range {}..={} Hz",
            shown(v),
            RATE_HZ.0,
            RATE_HZ.1
        ))
    }
}

/// The parser of `--prefix`: letters, digits, `_`, `-`, `.`; not empty. The length is checked
/// with the bus name in [`check`].
pub fn prefix(text: &str) -> Result<String, String> {
    check_name_part("the bus prefix", text)?;
    Ok(text.to_string())
}

/// The `vlca` command with the shared parsers on every subcommand's `--duration` and
/// `--speed`.
pub fn command() -> clap::Command {
    shared(Cli::command())
}

fn shared(mut cmd: clap::Command) -> clap::Command {
    let has = |cmd: &clap::Command, id: &str| cmd.get_arguments().any(|a| a.get_id() == id);
    if has(&cmd, "duration") {
        cmd = cmd.mut_arg("duration", |a| {
            a.value_parser(duration_s).allow_negative_numbers(true)
        });
    }
    if has(&cmd, "speed") {
        cmd = cmd.mut_arg("speed", |a| {
            a.value_parser(speed).allow_negative_numbers(true)
        });
    }
    let subs: Vec<String> = cmd
        .get_subcommands()
        .map(|s| s.get_name().to_string())
        .collect();
    for name in subs {
        cmd = cmd.mut_subcommand(name, shared);
    }
    cmd
}

impl Cli {
    /// True when `--json` was given (errors are then reported as JSON too).
    pub fn json(&self) -> bool {
        self.json
    }
}

/// Checks what the parsers cannot see alone: the iceoryx2 service name that the prefix
/// (`--prefix`, else `VLCA_BUS_PREFIX`, else `vlca`) and the `--bus` name make.
pub fn check(cli: &Cli) -> Result<(), HostError> {
    let prefix = match &cli.prefix {
        Some(p) => p.clone(),
        None => {
            let p = iceoryx::prefix();
            check_name_part(iceoryx::PREFIX_ENV, &p).map_err(HostError::Input)?;
            p
        }
    };
    // A bad `--bus` or robot file is reported (exit 2) where the map is built, in `cli::run`.
    if let Ok(map) = vlca_host::robot::BusMap::from_args(&cli.bus, cli.robot.as_deref()) {
        for b in &map.buses {
            if let BusSpec::Iceoryx2 { name } = &b.spec {
                check_service_name(&prefix, name)
                    .map_err(|e| HostError::Input(format!("--bus: {e}")))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::FromArgMatches;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        let m = command().try_get_matches_from(args)?;
        Cli::from_arg_matches(&m)
    }

    #[test]
    fn every_duration_and_speed_gets_the_shared_parser() {
        // Each subcommand with a `duration` (`speed`) takes 2.5 and refuses the rest by range.
        let mut seen = 0;
        for sub in command().get_subcommands() {
            for (id, good) in [("duration", "2.5"), ("speed", "2.5")] {
                if !sub.get_arguments().any(|a| a.get_id() == id) {
                    continue;
                }
                seen += 1;
                let name = sub.get_name();
                let mut base = vec!["vlca", name];
                if name == "replay" {
                    base.push("x.mcap");
                }
                let opt = format!("--{id}");
                let ok = [base.clone(), vec![opt.as_str(), good]].concat();
                assert!(parse(&ok).is_ok(), "{ok:?}");
                for bad in ["inf", "1e300", "-1", "NaN", "0", "1e-300", "x"] {
                    if id == "duration" && bad == "1e-300" {
                        continue; // a tiny duration is a valid (empty) run
                    }
                    let args = [base.clone(), vec![opt.as_str(), bad]].concat();
                    let e = parse(&args)
                        .err()
                        .unwrap_or_else(|| panic!("{args:?} accepted"));
                    assert_eq!(e.exit_code(), 2, "{args:?}");
                    let text = e.to_string();
                    assert!(text.contains(&opt), "{args:?}: {text}");
                    if bad != "x" {
                        assert!(text.contains("accepted range"), "{args:?}: {text}");
                    }
                }
            }
        }
        // stream, record, sim, demo, sysid, monitor (duration); sim, replay (speed).
        assert!(seen >= 8, "only {seen} options found");
    }

    #[test]
    fn prefixes_and_bus_names_are_checked() {
        for p in ["a/b", "", "a b"] {
            let e = parse(&["vlca", "--prefix", p, "scan"]).err();
            assert_eq!(e.map(|e| e.exit_code()), Some(2), "{p:?}");
        }
        let ok = parse(&["vlca", "--prefix", "t-1", "--bus", "iceoryx2:leg", "scan"]).unwrap();
        assert!(check(&ok).is_ok());
        let long = format!("iceoryx2:{}", "b".repeat(250));
        let cli = parse(&["vlca", "--prefix", "t-1", "--bus", &long, "scan"]).unwrap();
        let e = check(&cli).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains("at most 255"), "{e}");
    }
}
