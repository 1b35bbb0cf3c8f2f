//! `--foxglove ADDR` and its access flags, shared by the commands that offer the live view
//! (`vlca monitor`, `vlca stream`): the server itself is `vlca_host::foxglove` (feature `foxglove`).

use clap::Args;
use vlca_host::HostError;

/// The live Foxglove view's options.
#[derive(Args, Debug, Clone, Default)]
pub struct LiveArgs {
    /// Serve a live Foxglove view (WebSocket, subprotocol foxglove.sdk.v1) on ADDR, e.g.
    /// 127.0.0.1:8765 (port 0: any free port): the channels of our MCAP files and the nodes'
    /// parameters, read-only unless --foxglove-allow-writes.
    #[arg(long, value_name = "ADDR")]
    pub foxglove: Option<String>,
    /// Let Foxglove clients set parameters (each write goes to the node, which checks it as it
    /// checks `vlca param set`).
    #[arg(long, requires = "foxglove")]
    pub foxglove_allow_writes: bool,
    /// Allow --foxglove on an address beyond loopback (0.0.0.0, a LAN address).
    #[arg(long, requires = "foxglove")]
    pub foxglove_bind_any: bool,
}

/// The running live view, when `--foxglove` was given.
#[cfg(feature = "foxglove")]
pub type Live = vlca_host::foxglove::Live;

/// Stands in for the live view in a build without the `foxglove` feature (never made).
#[cfg(not(feature = "foxglove"))]
pub enum Live {}

#[cfg(not(feature = "foxglove"))]
impl Live {
    /// Never called: there is no value of this type.
    pub fn frame(&mut self, _bus: usize, _t_ns: u64, _frame: &vlca_protocol::CanFrame) {
        match *self {}
    }

    /// Never called: there is no value of this type.
    pub fn poll(
        &mut self,
        _send: &mut dyn FnMut(usize, &vlca_protocol::CanFrame) -> vlca_host::Result<()>,
    ) -> vlca_host::Result<()> {
        match *self {}
    }

    /// Never called: there is no value of this type.
    pub fn stop(self) {
        match self {}
    }
}

impl LiveArgs {
    /// Checks the address (beyond loopback needs `--foxglove-bind-any`: exit 2) and starts the
    /// server for the buses named `buses`, printing its URL on stderr; `None` without
    /// `--foxglove`. Called before any bus is opened.
    pub fn start(&self, buses: &[Option<String>]) -> Result<Option<Live>, HostError> {
        let Some(text) = &self.foxglove else {
            return Ok(None);
        };
        #[cfg(feature = "foxglove")]
        {
            use vlca_host::foxglove::{check_addr, LiveOptions};
            let addr = check_addr(text, self.foxglove_bind_any)?;
            let live = Live::start(
                &LiveOptions {
                    addr,
                    allow_writes: self.foxglove_allow_writes,
                    bind_any: self.foxglove_bind_any,
                },
                buses,
            )?;
            eprintln!("{}", live.banner());
            Ok(Some(live))
        }
        #[cfg(not(feature = "foxglove"))]
        {
            let _ = buses;
            Err(HostError::Input(format!(
                "--foxglove {text}: this vlca was built without the live view; build it with \
                 `cargo build -p vlca-host --features foxglove`"
            )))
        }
    }
}
