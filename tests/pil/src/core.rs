//! The two control cores the PIL test compares, behind `vlca-sim`'s [`ControlCore`]: the core
//! compiled for the host ([`NativeCore`]) and the same core in QEMU ([`QemuTarget`]).
//!
//! Both take a received frame at the time of the last tick: the UART link carries no time with
//! a frame, so the emulated node stamps it with the time of its last tick, and the native core
//! does the same so that the two see the same inputs bit for bit.

use crate::qemu::{QemuError, QemuTarget};
use vlca_firmware::{CurrentSample, ForceSample, Instant, Node, PhaseDuties};
use vlca_protocol::{CanFrame, FaultCode};
use vlca_sim::ControlCore;

/// The core compiled for the host, with the link's timing of frames (see the module docs).
#[derive(Clone, Debug)]
pub struct NativeCore {
    node: Node,
    now: Instant,
}

impl NativeCore {
    /// Wraps a node.
    pub fn new(node: Node) -> Self {
        Self {
            node,
            now: Instant::default(),
        }
    }

    /// The node, for read-only inspection.
    pub fn node(&self) -> &Node {
        &self.node
    }
}

impl ControlCore for NativeCore {
    type Error = core::convert::Infallible;

    fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, Self::Error> {
        self.now = now;
        self.node.current(now, sample, tx)
    }

    fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        self.now = now;
        self.node.force(now, sample, tx)
    }

    fn frame(
        &mut self,
        _now: Instant,
        frame: &CanFrame,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        self.node.frame(self.now, frame, tx)
    }

    fn driver_fault(
        &mut self,
        now: Instant,
        code: FaultCode,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), Self::Error> {
        ControlCore::driver_fault(&mut self.node, now, code, tx)
    }
}

impl ControlCore for QemuTarget {
    type Error = QemuError;

    fn current(
        &mut self,
        now: Instant,
        sample: &CurrentSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<PhaseDuties, QemuError> {
        QemuTarget::current(self, now, sample, tx)
    }

    fn force(
        &mut self,
        now: Instant,
        sample: &ForceSample,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), QemuError> {
        QemuTarget::force(self, now, sample, tx)
    }

    fn frame(
        &mut self,
        _now: Instant,
        frame: &CanFrame,
        tx: &mut Vec<CanFrame>,
    ) -> Result<(), QemuError> {
        QemuTarget::frame(self, frame, tx)
    }

    fn driver_fault(
        &mut self,
        _now: Instant,
        code: FaultCode,
        _tx: &mut Vec<CanFrame>,
    ) -> Result<(), QemuError> {
        // The link has no line for a driver-detected fault (the emulated bus never goes off).
        Err(QemuError::Unsupported(code))
    }
}
