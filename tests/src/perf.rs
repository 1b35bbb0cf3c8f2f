//! The generator's side of `docs/performance.md` (`cargo run -p vlca-tests --release --bin
//! performance-report`): statistics over repeated bench runs, the figures a bench writes to
//! `VLCA_BENCH_OUT`, the image size table of `firmware/boards/build-all.sh`, and the marked
//! sections of the document.
//!
//! Two kinds of figures live in the document:
//! - **deterministic** ones (board image sizes, QEMU instruction counts): the same sources give
//!   the same numbers, so `--check` compares them and the test script fails on a stale table;
//! - **wall-clock** ones (benches on a shared machine): each is the median of several runs with
//!   the lowest and highest beside it, and the load average around them. They are never gated.

use std::collections::BTreeMap;
use std::fmt::Write as _;

/// Median, lowest and highest of repeated measurements.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stat {
    /// Median (the mean of the two middle values for an even count).
    pub median: f64,
    /// Lowest value.
    pub min: f64,
    /// Highest value.
    pub max: f64,
    /// Number of values.
    pub n: usize,
}

impl Stat {
    /// The statistics of the finite values of `v`; `None` when there are none.
    pub fn of(v: &[f64]) -> Option<Self> {
        let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Some(Self {
            median,
            min: v[0],
            max: v[n - 1],
            n,
        })
    }

    /// `median [min..max]` with `decimals` digits after the point.
    pub fn show(&self, decimals: usize) -> String {
        if self.n == 1 {
            return format!("{:.*}", decimals, self.median);
        }
        format!(
            "{:.*} [{:.*}..{:.*}]",
            decimals, self.median, decimals, self.min, decimals, self.max
        )
    }
}

/// Why a bench's output file or the size table cannot be read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ParseError {
    /// A line is not `key<TAB>number`.
    #[error("line {line}: expected `key<TAB>number`, got {text:?}")]
    BadLine {
        /// 1-based line number.
        line: usize,
        /// The line.
        text: String,
    },
    /// A size row has too few columns or a column is not a number.
    #[error("size row {0:?}: expected `| image | chip | flash B | flash limit B | ...`")]
    BadSizeRow(String),
}

/// Reads the figures one bench run wrote (`key<TAB>value` per line). A key written twice keeps
/// its last value.
pub fn parse_bench_out(text: &str) -> Result<BTreeMap<String, f64>, ParseError> {
    let mut out = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = || ParseError::BadLine {
            line: i + 1,
            text: line.to_string(),
        };
        let (k, v) = line.split_once('\t').ok_or_else(bad)?;
        let v: f64 = v.trim().parse().map_err(|_| bad())?;
        out.insert(k.trim().to_string(), v);
    }
    Ok(out)
}

/// Collects several runs' figures into one [`Stat`] per key (a key missing from a run counts
/// only the runs that have it).
pub fn collect(runs: &[BTreeMap<String, f64>]) -> BTreeMap<String, Stat> {
    let mut keys: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
    for r in runs {
        for (k, v) in r {
            keys.entry(k.as_str()).or_default().push(*v);
        }
    }
    keys.into_iter()
        .filter_map(|(k, v)| Some((k.to_string(), Stat::of(&v)?)))
        .collect()
}

/// One image of `build-all.sh`'s size table.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ImageRow {
    /// Image name (`qemu`, `b-g431b-esc1`, `b-g431b-esc1-boot`, ...).
    pub image: String,
    /// Chip.
    pub chip: String,
    /// Flash used, bytes.
    pub flash: u64,
    /// Flash available to the image, bytes.
    pub flash_limit: u64,
    /// Static RAM, bytes.
    pub ram: u64,
    /// RAM available, bytes.
    pub ram_limit: u64,
}

/// Parses the rows of `build-all.sh`'s table (`| image | chip | flash B | flash limit B | flash
/// % | static RAM B | RAM limit B | RAM % |`); other lines are skipped.
pub fn parse_size_table(text: &str) -> Result<Vec<ImageRow>, ParseError> {
    let mut rows = Vec::new();
    for line in text.lines() {
        let cells: Vec<&str> = line
            .trim()
            .trim_matches('|')
            .split('|')
            .map(str::trim)
            .collect();
        if !line.trim_start().starts_with('|')
            || cells.len() < 8
            || cells[0] == "image"
            || cells[0].starts_with("---")
        {
            continue;
        }
        let num = |s: &str| {
            s.replace([' ', '\u{202f}'], "")
                .parse::<u64>()
                .map_err(|_| ParseError::BadSizeRow(line.to_string()))
        };
        rows.push(ImageRow {
            image: cells[0].to_string(),
            chip: cells[1].to_string(),
            flash: num(cells[2])?,
            flash_limit: num(cells[3])?,
            ram: num(cells[5])?,
            ram_limit: num(cells[6])?,
        });
    }
    Ok(rows)
}

/// `97796` as `97 796`, the way the documents write byte counts.
pub fn thousands(n: u64) -> String {
    let s = n.to_string();
    let mut out = String::new();
    for (i, c) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

/// The size section's table.
pub fn size_table(rows: &[ImageRow]) -> String {
    let mut t = String::from(
        "| image | chip | flash | of the image's flash | static RAM | of the RAM |\n|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let pct = |a: u64, b: u64| {
            if b == 0 {
                "-".to_string()
            } else {
                format!("{:.1} %", 100.0 * a as f64 / b as f64)
            }
        };
        let _ = writeln!(
            t,
            "| {} | {} | {} B | {} ({} B) | {} B | {} ({} B) |",
            r.image,
            r.chip,
            thousands(r.flash),
            pct(r.flash, r.flash_limit),
            thousands(r.flash_limit),
            thousands(r.ram),
            pct(r.ram, r.ram_limit),
            thousands(r.ram_limit),
        );
    }
    t
}

/// Why a marked section cannot be found or replaced.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SectionError {
    /// The opening or closing marker is missing, or they are out of order.
    #[error("docs/performance.md has no complete section {0:?} (markers `{1}` and `{2}`)")]
    Missing(String, String, String),
}

fn markers(name: &str) -> (String, String) {
    (
        format!("<!-- performance-report: {name} -->"),
        format!("<!-- /performance-report: {name} -->"),
    )
}

/// The text between a section's markers (without them).
pub fn section<'a>(doc: &'a str, name: &str) -> Result<&'a str, SectionError> {
    let (open, close) = markers(name);
    let missing = || SectionError::Missing(name.to_string(), open.clone(), close.clone());
    let a = doc.find(&open).ok_or_else(missing)? + open.len();
    let b = doc[a..].find(&close).ok_or_else(missing)? + a;
    Ok(doc[a..b].trim_matches('\n'))
}

/// `doc` with the body of section `name` replaced by `body`.
pub fn replace_section(doc: &str, name: &str, body: &str) -> Result<String, SectionError> {
    let (open, close) = markers(name);
    let missing = || SectionError::Missing(name.to_string(), open.clone(), close.clone());
    let a = doc.find(&open).ok_or_else(missing)? + open.len();
    let b = doc[a..].find(&close).ok_or_else(missing)? + a;
    Ok(format!(
        "{}\n{}\n{}",
        &doc[..a],
        body.trim_matches('\n'),
        &doc[b..]
    ))
}

/// A table of wall-clock figures: one row per `(label, key, decimals)`, the figure as
/// `median [min..max]` over the runs, or "not measured" when no run wrote the key.
pub fn stat_table(
    header: &str,
    stats: &BTreeMap<String, Stat>,
    rows: &[(&str, &str, usize)],
) -> String {
    let mut t = format!("| {header} | median [lowest..highest] |\n|---|---|\n");
    for (label, key, decimals) in rows {
        let v = stats
            .get(*key)
            .map_or_else(|| "not measured".to_string(), |s| s.show(*decimals));
        let _ = writeln!(t, "| {label} | {v} |");
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_of_an_even_count_is_the_mean_of_the_middle_two() {
        let s = Stat::of(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!((s.median, s.min, s.max, s.n), (2.5, 1.0, 4.0, 4));
        let s = Stat::of(&[5.0, f64::NAN, 1.0, 3.0]).unwrap();
        assert_eq!((s.median, s.n), (3.0, 3), "NaN is left out");
        assert!(Stat::of(&[f64::NAN]).is_none());
        assert_eq!(s.show(1), "3.0 [1.0..5.0]");
    }

    #[test]
    fn a_bench_file_with_a_bad_line_is_an_error_naming_it() {
        let ok = parse_bench_out("a\t1.5\n\nb\t-2\n").unwrap();
        assert_eq!(ok.get("a"), Some(&1.5));
        assert_eq!(ok.get("b"), Some(&-2.0));
        assert_eq!(
            parse_bench_out("a\t1\nb 2\n"),
            Err(ParseError::BadLine {
                line: 2,
                text: "b 2".into()
            })
        );
        assert!(parse_bench_out("a\tx\n").is_err());
    }

    #[test]
    fn runs_collect_per_key() {
        let r1 = parse_bench_out("a\t1\nb\t10\n").unwrap();
        let r2 = parse_bench_out("a\t3\n").unwrap();
        let c = collect(&[r1, r2]);
        assert_eq!(c["a"].median, 2.0);
        assert_eq!(c["b"].n, 1);
        let t = stat_table("q", &c, &[("A", "a", 0), ("C", "c", 0)]);
        assert!(t.contains("| A | 2 [1..3] |"), "{t}");
        assert!(t.contains("| C | not measured |"), "{t}");
    }

    #[test]
    fn the_build_all_table_parses_and_renders() {
        let text = "==> noise\n| image | chip | flash B | flash limit B | flash % | static RAM B | RAM limit B | RAM % |\n|---|---|---|---|---|---|---|---|\n| qemu | mps2-an386 | 76132 | 4194304 | 1.8 | 12 | 4194304 | 0.0 |\n";
        let rows = parse_size_table(text).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].flash, 76132);
        let t = size_table(&rows);
        assert!(t.contains("| qemu | mps2-an386 | 76 132 B |"), "{t}");
        assert!(parse_size_table("| a | b | x | 1 | 1 | 1 | 1 | 1 |").is_err());
    }

    #[test]
    fn a_section_is_replaced_between_its_markers_only() {
        let doc =
            "head\n<!-- performance-report: x -->\nold\n<!-- /performance-report: x -->\ntail\n";
        let new = replace_section(doc, "x", "new body").unwrap();
        assert_eq!(
            new,
            "head\n<!-- performance-report: x -->\nnew body\n<!-- /performance-report: x -->\ntail\n"
        );
        assert_eq!(section(&new, "x").unwrap(), "new body");
        assert!(matches!(section(doc, "y"), Err(SectionError::Missing(..))));
        let swapped = "<!-- /performance-report: x -->\n<!-- performance-report: x -->\n";
        assert!(section(swapped, "x").is_err());
    }

    #[test]
    fn thousands_groups_by_three() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(97796), "97 796");
        assert_eq!(thousands(1234567), "1 234 567");
    }
}
