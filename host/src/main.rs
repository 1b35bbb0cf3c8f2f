//! The `vlca` command-line tool. A thin shell over the `vlca_host` library: one module per
//! subcommand under `cli/`. `anyhow` lives here only; the library returns typed errors, which
//! `main` maps to the documented exit codes.
//!
//! With `--json`, a failure is also an object on stdout, `{"error": {"code", "kind",
//! "message"}}` (`vlca_host::error::exit::json_error`), with the same exit code; the human
//! message still goes to stderr.

mod cli;

use std::process::ExitCode;

use clap::FromArgMatches;
use vlca_host::error::exit;

fn main() -> ExitCode {
    restore_sigpipe();
    let code = run();
    ExitCode::from(u8::try_from(code).unwrap_or(1))
}

fn run() -> i32 {
    let parsed = cli::args::command()
        .try_get_matches()
        .and_then(|m| cli::Cli::from_arg_matches(&m));
    let args = match parsed {
        Ok(a) => a,
        Err(e) => {
            // The flag is not parsed yet: a `--json` anywhere before a `--` counts.
            let json = std::env::args()
                .take_while(|a| a != "--")
                .any(|a| a == "--json");
            use clap::error::ErrorKind as K;
            if json && !matches!(e.kind(), K::DisplayHelp | K::DisplayVersion) {
                let text = e.render().to_string();
                let first = text.lines().next().unwrap_or("").trim();
                let message = first.strip_prefix("error: ").unwrap_or(first);
                eprint!("{text}");
                cli::print_json(&exit::json_error(exit::USAGE, message));
                return exit::USAGE;
            }
            e.exit();
        }
    };
    let json = args.json();
    let result = cli::args::check(&args)
        .map_err(anyhow::Error::from)
        .and_then(|()| cli::run(args));
    match result {
        Ok(code) => code,
        Err(e) => {
            let code = cli::exit_code_of(&e);
            eprintln!("error: {e:#}");
            if json {
                cli::print_json(&exit::json_error(code, &format!("{e:#}")));
            }
            code
        }
    }
}

/// Restores the default action of SIGPIPE, which the Rust runtime ignores: `vlca monitor |
/// head` then ends quietly when `head` closes the pipe, as any Unix filter does, instead of
/// panicking on the failed write. Commands that drive nodes write their results only after the
/// nodes are disabled, so the signal cannot leave a node running.
fn restore_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first in `main`, before any thread exists; SIG_DFL is a valid action
    // for SIGPIPE and the previous handler is not needed.
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
