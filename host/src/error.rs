//! The library's error type and the exit codes the `vlca` binary maps it to.

use crate::transport::TransportError;

/// Exit codes of `vlca` (documented in `docs/host.md` and in `vlca --help`).
pub mod exit {
    /// Success.
    pub const OK: i32 = 0;
    /// Any other failure.
    pub const FAILURE: i32 = 1;
    /// Bad command line (clap's own code).
    pub const USAGE: i32 = 2;
    /// The bus could not be opened, or a transport error while running.
    pub const BUS: i32 = 3;
    /// A file could not be read, written or parsed.
    pub const FILE: i32 = 4;
    /// A node did not answer (unknown node id, nothing on the bus).
    pub const NO_NODE: i32 = 5;
    /// A node refused a parameter write or a command.
    pub const REJECTED: i32 = 6;
    /// A check failed (protocol hash mismatch, fit outside tolerance, node fault, duplicate id).
    pub const CHECK: i32 = 7;
    /// A node stopped answering during a run: no telemetry within the timeout (the node, its
    /// simulator or the bus is gone).
    pub const LOST: i32 = 8;
    /// A node is not enabled: it did not reach the enabled state, or it left it during a run
    /// (a fault, an emergency stop, a watchdog expiry, another host's disable).
    pub const NOT_ENABLED: i32 = 9;
    /// Stopped by Ctrl-C, SIGTERM or SIGHUP (after the nodes were disabled).
    pub const INTERRUPTED: i32 = 130;

    /// The name of an exit code, as the `kind` of a `--json` error object: `ok`, `failure`,
    /// `usage`, `bus`, `file`, `no_node`, `rejected`, `check`, `interrupted`.
    pub fn kind(code: i32) -> &'static str {
        match code {
            OK => "ok",
            USAGE => "usage",
            BUS => "bus",
            FILE => "file",
            NO_NODE => "no_node",
            REJECTED => "rejected",
            CHECK => "check",
            INTERRUPTED => "interrupted",
            _ => "failure",
        }
    }

    /// The `--json` error object of a failure: `{"error": {"code", "kind", "message"}}`.
    pub fn json_error(code: i32, message: &str) -> serde_json::Value {
        serde_json::json!({
            "error": {"code": code, "kind": kind(code), "message": message}
        })
    }
}

/// Everything that can go wrong in the host library.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// A transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// A file problem.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A node did not answer in time.
    #[error("node {node} did not answer within {timeout_ms} ms (is it on the bus? is `vlca sim` running?)")]
    NoResponse {
        /// Node id.
        node: u8,
        /// How long we waited.
        timeout_ms: u64,
    },
    /// No node answered a query to every node id.
    #[error("no node answered within {timeout_ms} ms (is `vlca sim` running? is the bus right?)")]
    NoNodes {
        /// How long we waited.
        timeout_ms: u64,
    },
    /// A node refused a parameter or command.
    #[error("node {node} rejected {what}: {reason}")]
    Rejected {
        /// Node id.
        node: u8,
        /// What was refused.
        what: String,
        /// The node's reason.
        reason: String,
    },
    /// A value given by the user is invalid.
    #[error("invalid input: {0}")]
    Input(String),
    /// A check failed.
    #[error("check failed: {0}")]
    Check(String),
    /// The simulator refused a configuration.
    #[error("simulator: {0}")]
    Sim(String),
    /// Encoding a message failed.
    #[error("protocol: {0}")]
    Protocol(String),
    /// Interrupted by the user.
    #[error("interrupted")]
    Interrupted,
    /// A node's telemetry stopped during a run.
    #[error("node {node} went silent: no telemetry for {silent_ms} ms (did its simulator or the bus go away?)")]
    Lost {
        /// Node id.
        node: u8,
        /// Time since its last telemetry, ms.
        silent_ms: u64,
    },
    /// A node did not reach, or left, the enabled state.
    #[error("node {node} is not enabled (state {state}, fault {fault}): {why}")]
    NotEnabled {
        /// Node id.
        node: u8,
        /// Its state.
        state: String,
        /// Its latched fault.
        fault: String,
        /// What that means here.
        why: String,
    },
    /// An error on one named bus of a map of several (`vlca_host::robot::BusMap`).
    // Not a `#[source]`: the message already holds it, and a chain would print it twice.
    #[error("bus {bus}: {error}")]
    OnBus {
        /// The bus's name.
        bus: String,
        /// What went wrong there.
        error: Box<HostError>,
    },
}

impl HostError {
    /// The process exit code for this error.
    pub fn exit_code(&self) -> i32 {
        match self {
            HostError::Transport(TransportError::BadSpec { .. }) => exit::USAGE,
            HostError::Transport(_) => exit::BUS,
            HostError::File { .. } => exit::FILE,
            HostError::NoResponse { .. } | HostError::NoNodes { .. } => exit::NO_NODE,
            HostError::Rejected { .. } => exit::REJECTED,
            HostError::Input(_) => exit::USAGE,
            HostError::Check(_) => exit::CHECK,
            HostError::Sim(_) | HostError::Protocol(_) => exit::FAILURE,
            HostError::Interrupted => exit::INTERRUPTED,
            HostError::Lost { .. } => exit::LOST,
            HostError::NotEnabled { .. } => exit::NOT_ENABLED,
            HostError::OnBus { error, .. } => error.exit_code(),
        }
    }

    /// The error itself, without the [`HostError::OnBus`] it may be wrapped in.
    pub fn inner(&self) -> &HostError {
        match self {
            HostError::OnBus { error, .. } => error.inner(),
            other => other,
        }
    }

    /// This error on bus `name` (unchanged without a name: the one unnamed bus).
    pub fn on_bus(self, name: Option<&str>) -> Self {
        match name {
            Some(bus) if !matches!(self, HostError::Interrupted) => HostError::OnBus {
                bus: bus.to_string(),
                error: Box::new(self),
            },
            _ => self,
        }
    }

    /// A file error for `path`.
    pub fn file(path: &std::path::Path, reason: impl std::fmt::Display) -> Self {
        HostError::File {
            path: path.display().to_string(),
            reason: reason.to_string(),
        }
    }
}

/// Result with [`HostError`].
pub type Result<T> = std::result::Result<T, HostError>;

#[cfg(test)]
mod tests {
    use super::exit;

    #[test]
    fn every_exit_code_has_its_own_kind() {
        let codes = [
            exit::OK,
            exit::FAILURE,
            exit::USAGE,
            exit::BUS,
            exit::FILE,
            exit::NO_NODE,
            exit::REJECTED,
            exit::CHECK,
            exit::INTERRUPTED,
        ];
        let mut kinds: Vec<&str> = codes.iter().map(|c| exit::kind(*c)).collect();
        kinds.sort_unstable();
        kinds.dedup();
        assert_eq!(kinds.len(), codes.len());
        let v = exit::json_error(exit::NO_NODE, "node 3 did not answer");
        assert_eq!(v["error"]["code"], 5);
        assert_eq!(v["error"]["kind"], "no_node");
    }
}
