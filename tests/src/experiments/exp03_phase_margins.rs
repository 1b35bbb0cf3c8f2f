//! Experiment 3: phase margins of PD_f, PD_m, PID_m and PD_m + DOB from the paper's open-loop
//! transfer functions with the paper's gains (purely analytic).
//!
//! The configuration is the paper's analysis: K_p 4, K_d,m 15, K_i 300, DOB Q at 15 Hz, loop
//! delay T = 1 ms (one 1 kHz sample), PD_f derivative filter at 100 Hz (the paper gives no
//! cutoff). The paper reports PD_m 47.6° and PD_f 17.1°; its own equations with these gains give
//! about 29° for PD_m with the 1 ms delay and about 45° without (docs/paper.md §2), so the gate is
//! the paper's ordering, and the numbers are reported.

use crate::complex::{Complex, ComplexExt};
use crate::freq::{margins, unstable_closed_loop_poles, Margins};
use crate::paper_model::{Controller, ForceLoop};
use crate::report::{fmt, ExperimentResult, Row};

/// Search band of the margins, Hz.
const BAND_HZ: (f64, f64) = (1e-3, 5e3);

/// Margins of each controller's loop gain `e^{-Ts} P^open`.
pub fn margins_of(f: &ForceLoop) -> Vec<(Controller, Margins)> {
    Controller::ALL
        .iter()
        .map(|&c| {
            (
                c,
                margins(|w| f.open_loop(c, Complex::jw(w)), BAND_HZ.0, BAND_HZ.1),
            )
        })
        .collect()
}

/// Poles at the origin of each controller's loop gain (integral action, and the DOB's
/// `1/(1 - Q)`).
pub fn origin_poles(c: Controller) -> u32 {
    match c {
        Controller::PdF | Controller::PdM => 0,
        Controller::PidM | Controller::PdMDob => 1,
    }
}

fn pm(m: &[(Controller, Margins)], c: Controller) -> f64 {
    m.iter()
        .find(|(k, _)| *k == c)
        .and_then(|(_, m)| m.phase_margin_deg)
        .unwrap_or(f64::NAN)
}

/// Runs experiment 3.
pub fn run() -> ExperimentResult {
    let mut r = ExperimentResult::new(3, "Phase margins (analytic)");
    let f = ForceLoop::PAPER_ANALYSIS;
    let with_delay = margins_of(&f);
    let no_delay = margins_of(&ForceLoop { delay_s: 0.0, ..f });
    let q60 = margins_of(&ForceLoop::PAPER_EXPERIMENT);
    let paper = |c: Controller| match c {
        Controller::PdF => "17.1°",
        Controller::PdM => "47.6°",
        _ => "-",
    };
    for (c, m) in &with_delay {
        let stable = unstable_closed_loop_poles(
            |w| f.open_loop(*c, Complex::jw(w)),
            origin_poles(*c),
            BAND_HZ.0,
            1e5,
        ) == 0;
        r.push(Row::gated(
            format!("{} closed loop stable (Nyquist), T = 1 ms", c.name()),
            "stable",
            if stable { "stable" } else { "unstable" },
            "stable",
            stable,
        ));
        r.push(Row::reported(
            format!("{} phase margin, T = 1 ms (crossover Hz)", c.name()),
            paper(*c),
            format!(
                "{}° ({} Hz)",
                fmt(m.phase_margin_deg.unwrap_or(f64::NAN), 1),
                fmt(m.crossover_hz.unwrap_or(f64::NAN), 1)
            ),
        ));
        r.push(Row::reported(
            format!("{} gain margin, T = 1 ms", c.name()),
            "-",
            format!("{} dB", fmt(m.gain_margin_db.unwrap_or(f64::NAN), 1)),
        ));
    }
    for (c, m) in &no_delay {
        r.push(Row::reported(
            format!("{} phase margin, no delay", c.name()),
            paper(*c),
            format!("{}°", fmt(m.phase_margin_deg.unwrap_or(f64::NAN), 1)),
        ));
    }
    let (pdf, pdm, pid, dob) = (
        pm(&with_delay, Controller::PdF),
        pm(&with_delay, Controller::PdM),
        pm(&with_delay, Controller::PidM),
        pm(&with_delay, Controller::PdMDob),
    );
    r.push(Row::gated(
        "ordering PM(PD_m) > PM(PD_f), T = 1 ms",
        "47.6° > 17.1°",
        format!("{} > {}", fmt(pdm, 1), fmt(pdf, 1)),
        "ordering holds",
        pdm > pdf,
    ));
    r.push(Row::gated(
        "ordering PM(PD_m+DOB) > PM(PID_m), Q 15 Hz, T = 1 ms",
        "DOB > PID",
        format!("{} > {}", fmt(dob, 1), fmt(pid, 1)),
        "ordering holds",
        dob > pid,
    ));
    let (pdf0, pdm0, pid0, dob0) = (
        pm(&no_delay, Controller::PdF),
        pm(&no_delay, Controller::PdM),
        pm(&no_delay, Controller::PidM),
        pm(&no_delay, Controller::PdMDob),
    );
    r.push(Row::gated(
        "both orderings without delay",
        "holds",
        format!(
            "{} > {}, {} > {}",
            fmt(pdm0, 1),
            fmt(pdf0, 1),
            fmt(dob0, 1),
            fmt(pid0, 1)
        ),
        "ordering holds",
        pdm0 > pdf0 && dob0 > pid0,
    ));
    let pdf_at = |hz: f64| {
        let g = ForceLoop {
            d_filter_hz: hz,
            ..f
        };
        let m = margins(
            |w| g.open_loop(Controller::PdF, Complex::jw(w)),
            BAND_HZ.0,
            BAND_HZ.1,
        );
        m.phase_margin_deg.unwrap_or(f64::NAN)
    };
    let (p30, p1k) = (pdf_at(30.0), pdf_at(1000.0));
    r.push(Row::gated(
        "PD_f margin vs its derivative-filter cutoff 30 Hz / 1 kHz (< PD_m)",
        "-",
        format!("{}° / {}°", fmt(p30, 1), fmt(p1k, 1)),
        "both below PD_m",
        p30 < pdm && p1k < pdm,
    ));
    r.push(Row::reported(
        "PD_m+DOB vs PID_m phase margin, Q 60 Hz, T = 1 ms",
        "-",
        format!(
            "{}° vs {}°",
            fmt(pm(&q60, Controller::PdMDob), 1),
            fmt(pm(&q60, Controller::PidM), 1)
        ),
    ));
    r
}
