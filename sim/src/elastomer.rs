//! Viscoelastic elastomer (and steel spring) models, and the library of the paper's materials.
//!
//! One model serves every material (`docs/paper.md` §6):
//!
//! ```text
//! x_e = x - s                                   (s: compression set, permanent offset)
//! g   = x_e (1 + β (x_e / x_ref)²)              (strain stiffening: the table's R² < 1)
//! F   = k_∞ g + Σ_i k_i (g - z_i) + b ẋ         (generalised Maxwell / Prony series + damping)
//! τ_i ż_i = g - z_i                             (relaxation states)
//! τ_set ṡ = c_set x - s   while x > s           (set grows under compression, never recovers)
//! ```
//!
//! The instantaneous stiffness is `k_0 = k_∞ + Σ k_i` (the table's stiffness); under a held
//! step the force relaxes by `Σ k_i (1 - e^{-t/τ_i}) / k_0`, which is solved to give the table's
//! creep after 300 s. `b` and the Prony branches give viscoelastic hysteresis, whose loop
//! shrinks as the rate falls. Every state update is an exact exponential, so the model is stable
//! at any time step (the material testbed runs its long holds at 1 s steps).
//!
//! Rate-independent hysteresis ([`SlipElements`]): four Maxwell-slip (Iwan) elements in
//! parallel, each a spring `k_j` in series with a Coulomb slider that slips at `k_j δ_j`:
//!
//! ```text
//! F += Σ_j k_j w_j,   w_j ← clamp(w_j + Δx_e, -δ_j, δ_j)        (a stop operator per element)
//! ```
//!
//! The update is exact for a deflection that moves monotonically over a step (a clamp, no
//! integration), so it is stable at any step and its loop is the same at 0.01 Hz as at 1 Hz.
//! The elements are off in every constructor; a world adds them ([`crate::spread::Spread`]) from
//! the material's [`ElastomerParams::hysteresis_fraction`].

/// Prony relaxation times, s: one per decade around the 300 s creep test (chosen; the paper
/// gives only the 300 s value). The shortest (2 s) keeps the dynamic stiffness within 0.1 % of
/// `k_0` from 1 Hz up, so the identified k_r of the chirp test is the instantaneous stiffness.
pub const PRONY_TAU_S: [f64; 3] = [2.0, 20.0, 120.0];
/// Share of the relaxing stiffness in each Prony branch (chosen).
pub const PRONY_WEIGHTS: [f64; 3] = [0.3, 0.3, 0.4];
/// Duration of the paper's stress-relaxation test, s (`docs/paper.md` §6).
pub const CREEP_TEST_S: f64 = 300.0;
/// Compression-set time constant, s (chosen: 1 h; ASTM D395 method B holds for 22 h, so the set
/// is complete by then).
pub const SET_TAU_S: f64 = 3600.0;
/// Displacement span of the sample linearity test and the sample model's `x_ref`, m
/// (0.5 mm on the 27 mm sample, chosen: about 2 % strain on top of the preload).
pub const SAMPLE_SPAN_M: f64 = 0.5e-3;
/// `x_ref` of an installed actuator elastomer, m: the deflection of PU 90A at about 5500 N
/// (1 mm at k_r = 5.5e6 N/m, `docs/paper.md` §1).
pub const INSTALLED_SPAN_M: f64 = 1.0e-3;

/// Half-width of the rate-independent hysteresis loop of an installed rubber at full slip, as a
/// fraction of the force at [`INSTALLED_SPAN_M`] (`k_0 · 1 mm`): 1 % (chosen; 55 N for PU 90A).
/// The paper shows hysteresis in its force-displacement figure but prints no width
/// (`docs/paper.md` §6); its linearity R² bounds it: a loop of half-width `h` about a line over
/// a span force `F` alone gives `1 - R² = 12 h²/F²` for a line fitted through both branches, so
/// PU 90A's 0.992 allows at most `h/F = √(0.008/12) = 2.6 %`. 1 % uses 15 % of that budget
/// (`1 - R² = 0.0012`) and leaves the rest to the strain stiffening β the model fits.
pub const HYSTERESIS_FRACTION: f64 = 0.01;
/// Slip deflections of the four slip elements as fractions of the span (chosen: 0.1 to 0.4, so
/// the loop opens gradually, Masing-like, and is fully open for peak-to-peak motions of 0.8 of
/// the span; with equal element stiffnesses they add `4 %` of `k_0` at small amplitude, the
/// amplitude-dependent stiffness of filled rubbers).
pub const SLIP_DEFLECTION_FRACTIONS: [f64; 4] = [0.1, 0.2, 0.3, 0.4];

/// Damping of the installed elastomer, N·s/m: the paper's `b_r` = 2.0e4 N·s/m plus the part of
/// its motor-side `b_m` N_m² (2.0e-4 N·m·s, `docs/paper.md` §1) that the simulator's loss split
/// moves off the motor shaft ([`crate::drivetrain::LOSS_SPLIT_B_M_NMS`]), so that the identifiable
/// sum `B = b_m N_m² + b_r` stays the paper's 22 199 N·s/m. About 21 979 N·s/m.
pub const ACTUATOR_DAMPING_NS_PER_M: f64 = {
    let n_m = 2.0 * core::f64::consts::PI * 2.111 / 0.004;
    2.0e4 + (2.0e-4 - crate::drivetrain::LOSS_SPLIT_B_M_NMS) * n_m * n_m
};

/// The eight materials of the paper's table (`docs/paper.md` §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Material {
    /// Spring steel (reference).
    SpringSteel,
    /// Polyurethane 90A (the paper's choice).
    Polyurethane90A,
    /// Fabric-reinforced silicone 70A.
    ReinforcedSilicone70A,
    /// Buna-N (nitrile) 90A.
    BunaN90A,
    /// Viton 75A.
    Viton75A,
    /// Polyurethane 80A.
    Polyurethane80A,
    /// EPDM 80A.
    Epdm80A,
    /// Silicone 90A.
    Silicone90A,
}

/// One row of the paper's material table (`docs/paper.md` §6). `None` where the paper has "-".
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaterialData {
    /// Display name.
    pub name: &'static str,
    /// Compression set, %.
    pub compression_set_pct: Option<f64>,
    /// Linearity R² of force vs displacement.
    pub linearity_r2: f64,
    /// Stiffness, N/m (table in N/mm × 1000).
    pub stiffness_n_per_m: f64,
    /// Modulus, N/mm².
    pub modulus_n_per_mm2: Option<f64>,
    /// Damping, N·s/m (testbed drivetrain damping subtracted).
    pub damping_ns_per_m: f64,
    /// Stress relaxation after 300 s, %.
    pub creep_pct: Option<f64>,
    /// Sample cost, USD.
    pub cost_usd: Option<f64>,
}

impl Material {
    /// All materials in the table's order.
    pub const ALL: [Material; 8] = [
        Material::SpringSteel,
        Material::Polyurethane90A,
        Material::ReinforcedSilicone70A,
        Material::BunaN90A,
        Material::Viton75A,
        Material::Polyurethane80A,
        Material::Epdm80A,
        Material::Silicone90A,
    ];

    /// The paper's measured values (`docs/paper.md` §6, Table "Summary of viscoelastic materials").
    pub const fn data(self) -> MaterialData {
        #[allow(clippy::too_many_arguments)]
        const fn row(
            name: &'static str,
            cs: Option<f64>,
            r2: f64,
            k_n_per_mm: f64,
            modulus: Option<f64>,
            b: f64,
            creep: Option<f64>,
            cost: Option<f64>,
        ) -> MaterialData {
            MaterialData {
                name,
                compression_set_pct: cs,
                linearity_r2: r2,
                stiffness_n_per_m: k_n_per_mm * 1000.0,
                modulus_n_per_mm2: modulus,
                damping_ns_per_m: b,
                creep_pct: creep,
                cost_usd: cost,
            }
        }
        match self {
            Material::SpringSteel => row(
                "spring steel",
                Some(0.0),
                0.996,
                860.8,
                None,
                0.0,
                Some(0.0),
                None,
            ),
            Material::Polyurethane90A => row(
                "polyurethane 90A",
                Some(2.0),
                0.992,
                8109.0,
                Some(112.5),
                16_000.0,
                Some(15.3),
                Some(19.40),
            ),
            Material::ReinforcedSilicone70A => row(
                "reinforced silicone 70A",
                Some(2.7),
                0.978,
                57_570.0,
                Some(798.7),
                242_000.0,
                None,
                Some(29.08),
            ),
            Material::BunaN90A => row(
                "Buna-N 90A",
                Some(2.8),
                0.975,
                11_270.0,
                Some(156.4),
                29_000.0,
                Some(25.0),
                Some(51.47),
            ),
            Material::Viton75A => row(
                "Viton 75A",
                Some(4.0),
                0.963,
                2430.0,
                Some(33.7),
                9000.0,
                Some(30.14),
                Some(105.62),
            ),
            Material::Polyurethane80A => row(
                "polyurethane 80A",
                Some(4.5),
                0.993,
                2266.0,
                Some(31.4),
                4000.0,
                Some(16.8),
                Some(19.40),
            ),
            Material::Epdm80A => row(
                "EPDM 80A",
                Some(6.48),
                0.939,
                6499.0,
                Some(90.2),
                16_000.0,
                Some(23.4),
                Some(35.28),
            ),
            Material::Silicone90A => row(
                "silicone 90A",
                None,
                0.983,
                12_460.0,
                Some(172.9),
                37_000.0,
                Some(10.7),
                Some(29.41),
            ),
        }
    }

    /// The material's name on the command line (`vlca sim --material`) and in Python
    /// (`vlca.Simulator(material=...)`): the one table of names both use.
    pub const fn name(self) -> &'static str {
        match self {
            Material::SpringSteel => "spring-steel",
            Material::Polyurethane90A => "pu90a",
            Material::ReinforcedSilicone70A => "silicone70a-reinforced",
            Material::BunaN90A => "buna-n90a",
            Material::Viton75A => "viton75a",
            Material::Polyurethane80A => "pu80a",
            Material::Epdm80A => "epdm80a",
            Material::Silicone90A => "silicone90a",
        }
    }

    /// Every [`Material::name`], comma-separated, for error messages.
    pub fn names() -> String {
        Material::ALL.map(Material::name).join(", ")
    }

    /// Parses a [`Material::name`] (case-insensitive; `-` and `_` are ignored) or an older alias
    /// such as `steel`, `polyurethane-90a`, `bunan90a`, `silicone70a`.
    pub fn from_name(name: &str) -> Option<Material> {
        let n: String = name
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
            .to_ascii_lowercase();
        Some(match n.as_str() {
            "steel" | "springsteel" => Material::SpringSteel,
            "pu90a" | "polyurethane90a" => Material::Polyurethane90A,
            "silicone70areinforced" | "reinforcedsilicone70a" | "rsilicone70a" | "silicone70a" => {
                Material::ReinforcedSilicone70A
            }
            "bunan90a" | "nitrile90a" | "nbr90a" => Material::BunaN90A,
            "viton75a" | "fkm75a" => Material::Viton75A,
            "pu80a" | "polyurethane80a" => Material::Polyurethane80A,
            "epdm80a" => Material::Epdm80A,
            "silicone90a" => Material::Silicone90A,
            _ => return None,
        })
    }

    /// Creep used by the model, %: the table's value, or 20 % (about the median of the
    /// measured rubbers) where the paper has none (reinforced silicone 70A).
    pub fn model_creep_pct(self) -> f64 {
        self.data().creep_pct.unwrap_or(20.0)
    }

    /// Compression set used by the model, %: the table's value, or 3 % where the paper has none
    /// (silicone 90A; about the median of the measured rubbers).
    pub fn model_compression_set_pct(self) -> f64 {
        self.data().compression_set_pct.unwrap_or(3.0)
    }
}

/// R² of the least-squares line through `y = u (1 + β u²)` sampled uniformly on `u ∈ [0, 1]`
/// (the static force-displacement curve of the linearity test, normalised).
pub fn cubic_r2(beta: f64) -> f64 {
    const N: usize = 501;
    let mut sx = 0.0;
    let mut sy = 0.0;
    let mut sxx = 0.0;
    let mut syy = 0.0;
    let mut sxy = 0.0;
    for i in 0..N {
        let u = i as f64 / (N - 1) as f64;
        let y = u * (1.0 + beta * u * u);
        sx += u;
        sy += y;
        sxx += u * u;
        syy += y * y;
        sxy += u * y;
    }
    let n = N as f64;
    let cov = sxy - sx * sy / n;
    cov * cov / ((sxx - sx * sx / n) * (syy - sy * sy / n))
}

/// The β for which [`cubic_r2`] equals `r2` (bisection; `r2` is clamped to [0.85, 1]).
pub fn beta_for_r2(r2: f64) -> f64 {
    let target = r2.clamp(0.85, 1.0);
    if target >= 1.0 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0_f64, 50.0_f64);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if cubic_r2(mid) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Parameters of one elastomer element.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ElastomerParams {
    /// Instantaneous small-strain stiffness k_0, N/m.
    pub k0_n_per_m: f64,
    /// Viscous damping b, N·s/m.
    pub damping_ns_per_m: f64,
    /// Stiffening coefficient β (0 = linear).
    pub beta: f64,
    /// Reference span of the stiffening term, m.
    pub x_ref_m: f64,
    /// Prony branches (stiffness k_i N/m, time constant τ_i s).
    pub prony: [(f64, f64); 3],
    /// Compression-set fraction c_set of the applied deflection.
    pub set_fraction: f64,
    /// Compression-set time constant, s.
    pub set_tau_s: f64,
    /// The material's rate-independent hysteresis: loop half-width at full slip as a fraction of
    /// `k_0` times [`INSTALLED_SPAN_M`] ([`HYSTERESIS_FRACTION`] for the rubbers, 0 for steel and
    /// for custom links). A property the world reads when it adds [`Self::slip`]; the model
    /// itself runs only `slip`.
    pub hysteresis_fraction: f64,
    /// The Maxwell-slip elements the model runs ([`SlipElements::NONE`] in every constructor,
    /// so an element built directly is the viscoelastic model alone).
    pub slip: SlipElements,
}

/// Rate-independent (friction) hysteresis: Maxwell-slip elements in parallel with the
/// viscoelastic model (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SlipElements {
    /// Each element's spring stiffness k_j, N/m (0 = absent).
    pub stiffness_n_per_m: [f64; 4],
    /// Each element's slip deflection δ_j, m (its slider slips at `k_j δ_j`).
    pub slip_m: [f64; 4],
}

impl SlipElements {
    /// No friction hysteresis.
    pub const NONE: Self = Self {
        stiffness_n_per_m: [0.0; 4],
        slip_m: [0.0; 4],
    };

    /// Elements whose loop half-width at full slip is `fraction · k0 · span_m`, with the slip
    /// deflections [`SLIP_DEFLECTION_FRACTIONS`] of `span_m` and equal stiffnesses. A negative,
    /// zero or non-finite input gives [`Self::NONE`].
    pub fn with_half_width(fraction: f64, k0_n_per_m: f64, span_m: f64) -> Self {
        let h = fraction * k0_n_per_m * span_m;
        if !(h > 0.0 && h.is_finite()) {
            return Self::NONE;
        }
        let sum: f64 = SLIP_DEFLECTION_FRACTIONS.iter().sum();
        let k = h / (sum * span_m);
        Self {
            stiffness_n_per_m: [k; 4],
            slip_m: SLIP_DEFLECTION_FRACTIONS.map(|c| c * span_m),
        }
    }

    /// Whether no element is present.
    pub fn is_none(&self) -> bool {
        self.stiffness_n_per_m.iter().all(|k| *k == 0.0)
    }

    /// Loop half-width at full slip, N (`Σ k_j δ_j`): the largest force the elements can hold
    /// at any deflection, so the bound of the error of a force computed from deflection alone.
    pub fn half_width_n(&self) -> f64 {
        self.stiffness_n_per_m
            .iter()
            .zip(self.slip_m)
            .map(|(k, d)| k * d)
            .sum()
    }

    /// Stiffness the elements add before any slips, N/m (`Σ k_j`).
    pub fn stiffness_sum_n_per_m(&self) -> f64 {
        self.stiffness_n_per_m.iter().sum()
    }

    /// Width of the loop (unloading minus loading force) at the centre of a symmetric cycle of
    /// peak-to-peak deflection `p2p_m`, N (Masing: an element of amplitude `A > δ` contributes
    /// `2 k min(A - δ, δ)`).
    pub fn loop_width_n(&self, p2p_m: f64) -> f64 {
        let a = 0.5 * p2p_m.abs();
        self.stiffness_n_per_m
            .iter()
            .zip(self.slip_m)
            .map(|(k, d)| 2.0 * k * (a - d).min(d).max(0.0))
            .sum()
    }

    /// Energy the elements dissipate per cycle of peak-to-peak deflection `p2p_m`, J (Masing:
    /// `4 k δ (A - δ)` per slipping element).
    pub fn loop_energy_j(&self, p2p_m: f64) -> f64 {
        let a = 0.5 * p2p_m.abs();
        self.stiffness_n_per_m
            .iter()
            .zip(self.slip_m)
            .map(|(k, d)| 4.0 * k * d * (a - d).max(0.0))
            .sum()
    }

    /// The same elements `factor` times stiffer (slip deflections kept, slip forces scaled).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            stiffness_n_per_m: self.stiffness_n_per_m.map(|k| k * factor),
            slip_m: self.slip_m,
        }
    }
}

impl ElastomerParams {
    /// A purely linear spring-damper (the paper's identified model, `F = k x + b ẋ`).
    pub fn linear(k_n_per_m: f64, b_ns_per_m: f64) -> Self {
        Self {
            k0_n_per_m: k_n_per_m,
            damping_ns_per_m: b_ns_per_m,
            beta: 0.0,
            x_ref_m: 1.0,
            prony: [(0.0, 1.0); 3],
            set_fraction: 0.0,
            set_tau_s: SET_TAU_S,
            hysteresis_fraction: 0.0,
            slip: SlipElements::NONE,
        }
    }

    /// The paper's identified actuator elastomer, linear: PU 90A installed and preloaded,
    /// k_r = 5.5e6 N/m (`docs/paper.md` §1), with the damping of the simulator's loss split,
    /// [`ACTUATOR_DAMPING_NS_PER_M`].
    /// Its material, polyurethane 90A, has the rubbers' [`HYSTERESIS_FRACTION`], which a world
    /// with hysteresis adds (the model as built runs without it).
    pub fn paper_linear() -> Self {
        Self {
            hysteresis_fraction: HYSTERESIS_FRACTION,
            ..Self::linear(5.5e6, ACTUATOR_DAMPING_NS_PER_M)
        }
    }

    /// The full model of a material sample as tested in the paper's testbed (46 mm × 27 mm):
    /// stiffness and damping from the table, β from the table's R², Prony weights from its creep
    /// and c_set from its compression set.
    pub fn sample(material: Material) -> Self {
        let d = material.data();
        Self::from_table(
            material,
            d.stiffness_n_per_m,
            d.damping_ns_per_m,
            d.linearity_r2,
            material.model_creep_pct(),
            material.model_compression_set_pct(),
            SAMPLE_SPAN_M,
        )
    }

    /// The material installed and preloaded in the actuator. The paper identifies PU 90A in the
    /// actuator at k_r = 5.5e6 N/m (`docs/paper.md` §1) against 8.109e6 N/m and 1.6e4 N·s/m for
    /// the sample (§6); the damping is the loss split's [`ACTUATOR_DAMPING_NS_PER_M`]. Every
    /// material is mapped with the same two ratios (geometry and preload of the actuator's
    /// elastomer pair), so PU 90A gives exactly these values.
    pub fn installed(material: Material) -> Self {
        let d = material.data();
        let pu = Material::Polyurethane90A.data();
        let k_ratio = 5.5e6 / pu.stiffness_n_per_m;
        let b_ratio = ACTUATOR_DAMPING_NS_PER_M / pu.damping_ns_per_m;
        Self::from_table(
            material,
            d.stiffness_n_per_m * k_ratio,
            d.damping_ns_per_m * b_ratio,
            d.linearity_r2,
            material.model_creep_pct(),
            material.model_compression_set_pct(),
            INSTALLED_SPAN_M,
        )
    }

    fn from_table(
        material: Material,
        k0: f64,
        b: f64,
        r2: f64,
        creep_pct: f64,
        set_pct: f64,
        span: f64,
    ) -> Self {
        let relaxed_at_300: f64 = PRONY_WEIGHTS
            .iter()
            .zip(PRONY_TAU_S.iter())
            .map(|(w, tau)| w * (1.0 - (-CREEP_TEST_S / tau).exp()))
            .sum();
        let g_total = (creep_pct / 100.0) / relaxed_at_300;
        let mut prony = [(0.0, 1.0); 3];
        for (i, p) in prony.iter_mut().enumerate() {
            *p = (k0 * g_total * PRONY_WEIGHTS[i], PRONY_TAU_S[i]);
        }
        Self {
            k0_n_per_m: k0,
            damping_ns_per_m: b,
            beta: beta_for_r2(r2),
            x_ref_m: span,
            prony,
            set_fraction: set_pct / 100.0,
            set_tau_s: SET_TAU_S,
            hysteresis_fraction: match material {
                Material::SpringSteel => 0.0,
                _ => HYSTERESIS_FRACTION,
            },
            slip: SlipElements::NONE,
        }
    }

    /// Long-term (fully relaxed) stiffness k_∞, N/m.
    pub fn k_inf_n_per_m(&self) -> f64 {
        self.k0_n_per_m - self.prony.iter().map(|p| p.0).sum::<f64>()
    }
}

/// An elastomer element with its internal states.
#[derive(Clone, Copy, Debug)]
pub struct Elastomer {
    /// Parameters.
    pub params: ElastomerParams,
    z: [f64; 3],
    set_m: f64,
    cached_dt: f64,
    decay: [f64; 3],
    set_decay: f64,
    /// Slip elements' spring elongations w_j, m.
    w: [f64; 4],
    /// `x - s` at the last committed step (the stop operators' input), m.
    xe_last: f64,
    /// Whether any slip element is present (skips their arithmetic otherwise).
    slip_on: bool,
}

impl Elastomer {
    /// A relaxed, unset element.
    pub fn new(params: ElastomerParams) -> Self {
        Self {
            params,
            z: [0.0; 3],
            set_m: 0.0,
            cached_dt: f64::NAN,
            decay: [0.0; 3],
            set_decay: 0.0,
            w: [0.0; 4],
            xe_last: 0.0,
            slip_on: !params.slip.is_none(),
        }
    }

    /// The slip elements' elongations after the deflection moves to `x_m` from the last
    /// committed step (the stop operator, exact for a monotone move).
    #[inline]
    fn slip_trial(&self, x_m: f64) -> [f64; 4] {
        let s = &self.params.slip;
        let dx = (x_m - self.set_m) - self.xe_last;
        let mut w = self.w;
        for (w, d) in w.iter_mut().zip(s.slip_m) {
            // min/max rather than clamp: a negative or NaN δ from a caller must not panic.
            let d = d.abs();
            *w = (*w + dx).min(d).max(-d);
        }
        w
    }

    /// Force the slip elements hold at deflection `x_m`, N (0 without elements).
    pub fn slip_force_n(&self, x_m: f64) -> f64 {
        if !self.slip_on {
            return 0.0;
        }
        let w = self.slip_trial(x_m);
        let k = &self.params.slip.stiffness_n_per_m;
        k[0] * w[0] + k[1] * w[1] + k[2] * w[2] + k[3] * w[3]
    }

    /// Puts the slip elements at rest at deflection `x_m` (no force held), as after a long rest
    /// there: a plant placed at a preload starts with no hysteresis memory.
    pub fn settle_at(&mut self, x_m: f64) {
        self.w = [0.0; 4];
        self.xe_last = x_m - self.set_m;
    }

    fn strain(&self, x_m: f64) -> f64 {
        let p = &self.params;
        let xe = x_m - self.set_m;
        let u = xe / p.x_ref_m;
        xe * (1.0 + p.beta * u * u)
    }

    /// Force for deflection `x_m` (positive = compressed) and rate `v_m_s`, N.
    pub fn force_n(&self, x_m: f64, v_m_s: f64) -> f64 {
        let p = &self.params;
        let g = self.strain(x_m);
        let mut f = p.k0_n_per_m * g + p.damping_ns_per_m * v_m_s;
        for (i, (k, _)) in p.prony.iter().enumerate() {
            f -= k * self.z[i];
        }
        if self.slip_on {
            f += self.slip_force_n(x_m);
        }
        f
    }

    /// Advances the relaxation and compression-set states by `dt_s` at deflection `x_m`.
    pub fn step(&mut self, dt_s: f64, x_m: f64) {
        if dt_s != self.cached_dt {
            self.cached_dt = dt_s;
            for (i, (_, tau)) in self.params.prony.iter().enumerate() {
                self.decay[i] = (-dt_s / tau).exp();
            }
            self.set_decay = (-dt_s / self.params.set_tau_s).exp();
        }
        if self.slip_on {
            self.w = self.slip_trial(x_m);
            self.xe_last = x_m - self.set_m;
        }
        let g = self.strain(x_m);
        for i in 0..3 {
            self.z[i] = g + (self.z[i] - g) * self.decay[i];
        }
        let target = self.params.set_fraction * x_m;
        if x_m > self.set_m && target > self.set_m {
            self.set_m = target + (self.set_m - target) * self.set_decay;
        }
    }

    /// New parameters, keeping the states (the cached decay factors are recomputed).
    pub fn set_params(&mut self, params: ElastomerParams) {
        self.params = params;
        self.cached_dt = f64::NAN;
        self.slip_on = !params.slip.is_none();
    }

    /// Permanent compression set, m.
    pub fn set_m(&self) -> f64 {
        self.set_m
    }

    /// Energy stored in the elastic branches at deflection `x_m`, J (for energy checks).
    pub fn stored_energy_j(&self, x_m: f64) -> f64 {
        let p = &self.params;
        let xe = x_m - self.set_m;
        let u2 = (xe / p.x_ref_m).powi(2);
        let slip: f64 = (0..4)
            .map(|j| 0.5 * p.slip.stiffness_n_per_m[j] * self.w[j] * self.w[j])
            .sum();
        0.5 * p.k0_n_per_m * xe * xe * (1.0 + 0.5 * p.beta * u2) + slip
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_parses_back_to_its_material() {
        for m in Material::ALL {
            assert_eq!(Material::from_name(m.name()), Some(m), "{}", m.name());
        }
        let mut names = Material::ALL.map(Material::name);
        names.sort_unstable();
        assert!(names.windows(2).all(|w| w[0] != w[1]), "names must differ");
        assert_eq!(Material::from_name("steel"), Some(Material::SpringSteel));
        assert_eq!(Material::from_name("paper"), None);
    }

    #[test]
    fn beta_inverts_r2() {
        for m in Material::ALL {
            let r2 = m.data().linearity_r2;
            let b = beta_for_r2(r2);
            assert!((cubic_r2(b) - r2).abs() < 1e-9, "{m:?}");
        }
    }

    #[test]
    fn installed_pu90a_is_the_identified_elastomer() {
        let p = ElastomerParams::installed(Material::Polyurethane90A);
        assert!((p.k0_n_per_m - 5.5e6).abs() < 1e-6);
        assert!((p.damping_ns_per_m - ACTUATOR_DAMPING_NS_PER_M).abs() < 1e-9);
        // The loss split keeps the paper's identifiable sum B = b_m N_m² + b_r.
        let d = crate::drivetrain::DrivetrainParams::default();
        let b = d.reflected_damping_ns_per_m() + p.damping_ns_per_m;
        assert!((b - 22_199.0).abs() < 5.0, "B = {b}");
        assert!((p.damping_ns_per_m - 21_979.0).abs() < 1.0);
    }

    #[test]
    fn held_step_relaxes_by_the_creep_fraction() {
        let mut e = Elastomer::new(ElastomerParams::sample(Material::Polyurethane90A));
        let x = 1e-4;
        let f0 = e.force_n(x, 0.0);
        for _ in 0..300 {
            e.step(1.0, x);
        }
        let drop = 1.0 - e.force_n(x, 0.0) / f0;
        // Set adds a little: c_set (1 - e^{-300/3600}) = 0.16 % for PU 90A.
        assert!((drop - 0.153).abs() < 0.004, "drop {drop}");
    }
}
