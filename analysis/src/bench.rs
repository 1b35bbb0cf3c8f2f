//! The figures a bench hands to `performance-report` (`tests/src/bin/performance-report.rs`):
//! one `key<TAB>value` line per figure, appended to the file that `VLCA_BENCH_OUT` names, so
//! that the report reads numbers rather than parsing the bench's text.

use std::io::Write;

/// The environment variable naming the file a bench appends its figures to.
pub const OUT_ENV: &str = "VLCA_BENCH_OUT";

/// Appends `key<TAB>value` to the file [`OUT_ENV`] names; does nothing when it is unset. A file
/// that cannot be written is reported on stderr, and the bench goes on.
pub fn report(key: &str, value: f64) {
    let Some(path) = std::env::var_os(OUT_ENV) else {
        return;
    };
    let written = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| writeln!(f, "{key}\t{value}"));
    if let Err(e) = written {
        eprintln!("{OUT_ENV} {}: {e}", path.to_string_lossy());
    }
}
