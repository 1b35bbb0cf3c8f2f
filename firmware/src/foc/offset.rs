//! Phase-current offset calibration, run with the bridge open when the node is enabled.

/// Outcome of one calibration sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OffsetStatus {
    /// Still averaging.
    Running,
    /// Done; the offsets are within the limit and now in use.
    Done,
    /// Done, but an offset exceeded the limit (`FaultCode::CurrentOffsetCalibration`).
    Failed,
}

/// Averages the phase currents over a fixed number of samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OffsetCalibrator {
    sum: [f32; 3],
    count: u32,
    target: u32,
    inv_target: f32,
    max_a: f32,
    /// Offsets in use, A (subtracted from every sample).
    pub offsets: [f32; 3],
}

impl OffsetCalibrator {
    /// A calibrator averaging `samples` samples and accepting offsets up to `max_a`.
    pub fn new(samples: u32, max_a: f32) -> Self {
        let target = samples.max(1);
        Self {
            sum: [0.0; 3],
            count: 0,
            target,
            inv_target: 1.0 / target as f32,
            max_a,
            offsets: [0.0; 3],
        }
    }

    /// Takes a new sample count and limit, keeping the offsets in use (they are measured, not
    /// configured).
    pub fn configure(&mut self, samples: u32, max_a: f32) {
        let target = samples.max(1);
        self.target = target;
        self.inv_target = 1.0 / target as f32;
        self.max_a = max_a;
    }

    /// Starts a new calibration (offsets in use are kept until it finishes).
    pub fn start(&mut self) {
        self.sum = [0.0; 3];
        self.count = 0;
    }

    /// Adds one sample of raw phase currents.
    pub fn add(&mut self, i: [f32; 3]) -> OffsetStatus {
        for (s, x) in self.sum.iter_mut().zip(i) {
            *s += x;
        }
        self.count += 1;
        if self.count < self.target {
            return OffsetStatus::Running;
        }
        let mean = self.sum.map(|s| s * self.inv_target);
        if mean.iter().all(|m| m.is_finite() && m.abs() <= self.max_a) {
            self.offsets = mean;
            OffsetStatus::Done
        } else {
            OffsetStatus::Failed
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_and_rejects_large_offsets() {
        let mut c = OffsetCalibrator::new(64, 2.0);
        c.start();
        let mut st = OffsetStatus::Running;
        for k in 0..64 {
            let noise = if k % 2 == 0 { 0.05 } else { -0.05 };
            st = c.add([0.3 + noise, -0.2, 0.1 - noise]);
        }
        assert_eq!(st, OffsetStatus::Done);
        assert!((c.offsets[0] - 0.3).abs() < 1e-5 && (c.offsets[1] + 0.2).abs() < 1e-5);

        c.start();
        for _ in 0..63 {
            assert_eq!(c.add([3.0, 0.0, 0.0]), OffsetStatus::Running);
        }
        assert_eq!(c.add([3.0, 0.0, 0.0]), OffsetStatus::Failed);
        assert!((c.offsets[0] - 0.3).abs() < 1e-5, "old offsets kept");
    }
}
