//! The iceoryx2 virtual bus (`vlca_host::transport::iceoryx::IceoryxBus`) as a Python class, the
//! engine behind the python-can interface `vlca.can_interface.VlcaBus`.
//!
//! The bus is shared by Python threads (python-can's `Notifier` receives on its own thread while
//! the main thread sends), so the transport sits behind a mutex that a waiting receiver releases
//! between polls, and every wait runs with the GIL released.

use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use pyo3::prelude::*;
use vlca_host::transport::iceoryx::IceoryxBus;
use vlca_host::transport::{Transport, TransportError};
use vlca_protocol::CanFrame;

use crate::errors::BusError;
use crate::frame::{frame_from_parts, frame_to_tuple, FrameTuple};

/// A wait first spins this long: a busy poll of iceoryx2 answers in microseconds, a sleep costs
/// tens of microseconds (`vlca_host::transport::SPIN_BEFORE_SLEEP`, docs/host.md).
const SPIN: Duration = vlca_host::transport::SPIN_BEFORE_SLEEP;
/// Then it polls at this period, for up to [`FAST_POLL_WINDOW`] of waiting.
const FAST_POLL: Duration = vlca_host::transport::POLL_SLEEP;
/// How long a wait polls at [`FAST_POLL`] before it slows to [`SLOW_POLL`].
const FAST_POLL_WINDOW: Duration = Duration::from_millis(5);
/// The poll period of a long wait: an idle `can.logger` then costs a few hundred wake-ups per
/// second instead of twenty thousand, for at most this much extra latency.
const SLOW_POLL: Duration = Duration::from_micros(500);
/// The GIL is taken back this often during a wait, to deliver Ctrl-C (`KeyboardInterrupt`).
const SIGNAL_CHECK: Duration = Duration::from_millis(50);

fn bus_err(e: TransportError) -> PyErr {
    BusError::new_err(e.to_string())
}

/// One participant on the iceoryx2 bus that `vlca sim` serves.
///
/// It never receives its own frames. The service name is `<prefix>/<name>/frames` with the prefix
/// taken from the environment variable `VLCA_BUS_PREFIX` (default `vlca`) when the bus is opened.
#[pyclass(module = "vlca._vlca", name = "IceoryxBus", frozen)]
pub struct PyIceoryxBus {
    name: String,
    inner: Mutex<Option<IceoryxBus>>,
}

impl PyIceoryxBus {
    fn lock(&self) -> MutexGuard<'_, Option<IceoryxBus>> {
        // A panic while holding the lock cannot leave the transport half-updated in a way that
        // matters here (every call is one send or one receive), so a poisoned lock is reused.
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// One non-blocking receive; `Err` text when the bus is closed.
    fn poll_once(&self) -> Result<Option<CanFrame>, PollError> {
        let mut guard = self.lock();
        let bus = guard.as_mut().ok_or(PollError::Closed)?;
        bus.try_recv().map_err(PollError::Transport)
    }

    /// Waits for a frame until `deadline` or for at most [`SIGNAL_CHECK`], whichever comes first;
    /// `start` is when the whole wait began (it selects spin, fast or slow polling).
    fn wait_slice(
        &self,
        start: Instant,
        deadline: Option<Instant>,
    ) -> Result<Option<CanFrame>, PollError> {
        let slice_end = Instant::now() + SIGNAL_CHECK;
        loop {
            if let Some(f) = self.poll_once()? {
                return Ok(Some(f));
            }
            let now = Instant::now();
            if deadline.is_some_and(|d| now >= d) || now >= slice_end {
                return Ok(None);
            }
            let waited = now - start;
            if waited < SPIN {
                std::hint::spin_loop();
                continue;
            }
            let period = if waited < FAST_POLL_WINDOW {
                FAST_POLL
            } else {
                SLOW_POLL
            };
            let until = deadline.map_or(slice_end, |d| d.min(slice_end));
            std::thread::sleep(period.min(until.saturating_duration_since(now)));
        }
    }
}

enum PollError {
    Closed,
    Transport(TransportError),
}

impl From<PollError> for PyErr {
    fn from(e: PollError) -> Self {
        match e {
            PollError::Closed => BusError::new_err("the bus is closed"),
            PollError::Transport(e) => bus_err(e),
        }
    }
}

#[pymethods]
impl PyIceoryxBus {
    /// Attaches to the iceoryx2 bus `name` (created when this is the first participant).
    ///
    /// Raises `BusError` when iceoryx2 cannot open the service.
    #[new]
    fn new(name: &str) -> PyResult<Self> {
        let bus = IceoryxBus::open(name).map_err(bus_err)?;
        Ok(Self {
            name: name.to_string(),
            inner: Mutex::new(Some(bus)),
        })
    }

    /// The bus name given at construction.
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// Sends one frame: `arbitration_id` (11 bit), `data` (<= 8 bytes classic, an FD length
    /// for FD), `is_fd`.
    fn send(&self, arbitration_id: u32, data: &[u8], is_fd: bool) -> PyResult<()> {
        let frame = frame_from_parts(arbitration_id, data, is_fd)?;
        let mut guard = self.lock();
        let bus = guard
            .as_mut()
            .ok_or_else(|| BusError::new_err("the bus is closed"))?;
        bus.send(&frame).map_err(bus_err)
    }

    /// Receives one frame as `(arbitration_id, data, is_fd)`, waiting up to `timeout` seconds
    /// (`None`, `inf` or a timeout beyond what the clock can represent: forever; `0`: do not
    /// wait). Returns `None` on timeout; a negative or NaN timeout raises `ValueError`. The GIL
    /// is released while waiting, and Ctrl-C interrupts the wait.
    #[pyo3(signature = (timeout=None))]
    fn recv<'py>(
        &self,
        py: Python<'py>,
        timeout: Option<f64>,
    ) -> PyResult<Option<FrameTuple<'py>>> {
        let start = Instant::now();
        let deadline = match timeout {
            None => None,
            // A deadline the clock cannot hold (1e19 s overflows `Instant`) is no deadline.
            Some(t) if t.is_finite() && t >= 0.0 => Duration::try_from_secs_f64(t)
                .ok()
                .and_then(|d| start.checked_add(d)),
            Some(t) if t.is_infinite() && t > 0.0 => None,
            Some(t) => {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "timeout must be a non-negative number of seconds or None, got {t}"
                )))
            }
        };
        loop {
            let got = if deadline.is_some_and(|d| d <= start) {
                self.poll_once()?
            } else {
                py.detach(|| self.wait_slice(start, deadline))?
            };
            if let Some(f) = got {
                return Ok(Some(frame_to_tuple(py, &f)));
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Ok(None);
            }
            py.check_signals()?;
        }
    }

    /// Frames that other participants sent but this one missed (sequence gaps), since opening.
    fn lost_frames(&self) -> u64 {
        self.lock().as_ref().map_or(0, |b| b.lost_frames())
    }

    /// True once `close()` was called.
    #[getter]
    fn closed(&self) -> bool {
        self.lock().is_none()
    }

    /// Detaches from the bus. Further `send`/`recv` raise `BusError`; closing twice is harmless.
    fn close(&self) {
        self.lock().take();
    }

    fn __repr__(&self) -> String {
        format!("IceoryxBus({:?})", self.name)
    }
}
