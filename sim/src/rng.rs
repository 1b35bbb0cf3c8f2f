//! Seeded random numbers for the sensor noise and the bus fault injection (ChaCha8: the same
//! seed gives the same stream on every platform).
//!
//! Gaussian deviates come from a 4097-point table of the inverse normal CDF (Acklam's rational
//! approximation, relative error 1.2e-9) with linear interpolation: one 64-bit draw and no
//! transcendental function per sample (Box-Muller was the largest cost of a tick). The distribution is
//! the normal one truncated at ±3.5σ (standard deviation 0.998).

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::OnceLock;

const TABLE_BITS: u32 = 12;
const TABLE_N: usize = 1 << TABLE_BITS;

/// Inverse of the standard normal CDF (Acklam's algorithm).
pub fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

fn table() -> &'static [f64; TABLE_N + 1] {
    static T: OnceLock<Box<[f64; TABLE_N + 1]>> = OnceLock::new();
    T.get_or_init(|| {
        let mut t = Box::new([0.0; TABLE_N + 1]);
        for (i, v) in t.iter_mut().enumerate() {
            *v = inverse_normal_cdf((i as f64 + 0.5) / (TABLE_N as f64 + 1.0));
        }
        t
    })
}

/// A seeded generator with a Gaussian sampler (Box-Muller, both outputs used).
#[derive(Clone, Debug)]
pub struct SimRng {
    rng: ChaCha8Rng,
    table: &'static [f64; TABLE_N + 1],
}

impl SimRng {
    /// A generator from `seed` and a stream number (so sub-systems draw independent streams).
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Self {
            rng,
            table: table(),
        }
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.rng.gen::<f64>()
    }

    /// A uniform integer in `0..n` (`n` > 0).
    pub fn below(&mut self, n: u32) -> u32 {
        self.rng.gen_range(0..n.max(1))
    }

    /// Standard normal (table-based, truncated at ±3.5σ).
    pub fn gaussian(&mut self) -> f64 {
        let r = self.rng.next_u64();
        let i = (r >> (64 - TABLE_BITS)) as usize;
        let frac = ((r >> 11) & ((1 << 41) - 1)) as f64 * (1.0 / (1u64 << 41) as f64);
        let (a, b) = (self.table[i], self.table[i + 1]);
        a + (b - a) * frac
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_cdf_known_values() {
        assert!((inverse_normal_cdf(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((inverse_normal_cdf(0.5)).abs() < 1e-12);
        assert!((inverse_normal_cdf(0.001) + 3.090_232_306).abs() < 1e-7);
    }

    #[test]
    fn gaussian_moments_and_determinism() {
        let mut r = SimRng::new(3, 0);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0, 0.0);
        for _ in 0..n {
            let g = r.gaussian();
            s1 += g;
            s2 += g * g;
        }
        let mean = s1 / n as f64;
        let sd = (s2 / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.01, "{mean}");
        assert!((sd - 1.0).abs() < 0.01, "{sd}");
        let mut a = SimRng::new(9, 1);
        let mut b = SimRng::new(9, 1);
        for _ in 0..100 {
            assert_eq!(a.gaussian().to_bits(), b.gaussian().to_bits());
        }
    }
}
