//! The register-level check: after init, the registers that carry the board data are read
//! back and compared with what [`BoardConfig`] asks for, one defmt line each, `ok` or
//! `MISMATCH`. `docs/flashing.md`'s bring-up checklist starts by reading this report; a
//! mismatch means the HAL or the glue did not program what the host tests validated.

use embassy_stm32::pac;
use vlca_board_config::{BoardConfig, ClockSource, Conversion};

fn verdict(ok: bool) -> &'static str {
    if ok {
        "ok"
    } else {
        "MISMATCH"
    }
}

/// Logs the read-back report; returns whether every check passed.
pub fn report(board: &BoardConfig) -> bool {
    let mut all = true;
    let mut check = |name: &str, ok: bool| {
        all &= ok;
        defmt::info!("vlca: readback {}: {}", name, verdict(ok));
    };

    // TIM1 dead time and safe state.
    let bdtr = pac::TIM1.bdtr().read();
    let cr2 = pac::TIM1.cr2().read();
    let dtg_ok = board.bridge.dtg().is_ok_and(|d| d == bdtr.dtg());
    defmt::info!(
        "vlca: TIM1 BDTR {=u32:#010x} (DTG {}, OSSI {}, OSSR {}, BKE {}, MOE {}, LOCK {}), CR2 {=u32:#010x}",
        bdtr.0,
        bdtr.dtg(),
        bdtr.ossi() as u8,
        bdtr.ossr() as u8,
        bdtr.bke(0),
        bdtr.moe(),
        bdtr.lock() as u8,
        cr2.0
    );
    check("TIM1 dead time", dtg_ok);
    let idle_low = (0..3).all(|n| !cr2.ois(n) && !cr2.oisn(n));
    check(
        "TIM1 off state (OSSI, OSSR, idle low)",
        bdtr.ossi() as u8 == 1 && bdtr.ossr() as u8 == 1 && idle_low,
    );
    check("TIM1 break (system sources)", bdtr.bke(0) && !bdtr.aoe());
    check("TIM1 MOE clear at boot", !bdtr.moe());
    let fz = pac::DBGMCU.apb2fzr().read();
    let fz1 = pac::DBGMCU.apb1lfzr().read();
    check("DBGMCU TIM1 and IWDG stop", fz.tim1() && fz1.iwdg());
    let cfgr2 = pac::SYSCFG.cfgr2().read();
    check(
        "SYSCFG lockup/parity/ECC to break",
        cfgr2.cll() && cfgr2.spl() && cfgr2.eccl(),
    );

    let f = pac::timer::vals::FilterValue::FDTS_DIV4_N8;
    let (m, d) = (
        pac::TIM4.ccmr_input(0).read(),
        pac::TIM2.ccmr_input(0).read(),
    );
    check(
        "encoder input filters",
        m.icf(0) == f && m.icf(1) == f && d.icf(0) == f && d.icf(1) == f,
    );

    // Op-amps: enabled, biased PGA at the board data's gain (×16 on both boards: PGA_GAIN
    // 0b01011, VM_SEL PGA), internal output.
    use pac::opamp::vals::PgaGain;
    let gain = match board.current.pga_gain {
        2 => PgaGain::GAIN2_INPUT_VINM0,
        4 => PgaGain::GAIN4_INPUT_VINM0,
        8 => PgaGain::GAIN8_INPUT_VINM0,
        32 => PgaGain::GAIN32_INPUT_VINM0,
        64 => PgaGain::GAIN64_INPUT_VINM0,
        _ => PgaGain::GAIN16_INPUT_VINM0,
    };
    for (i, opamp) in [pac::OPAMP1, pac::OPAMP2, pac::OPAMP3]
        .into_iter()
        .enumerate()
    {
        let csr = opamp.csr().read();
        defmt::info!("vlca: OPAMP{} CSR {=u32:#010x}", i + 1, csr.0);
        let ok = csr.opampen()
            && csr.pga_gain() == gain
            && csr.vm_sel() == pac::opamp::vals::VmSel::PGA
            && csr.opaintoen();
        check("OPAMP enabled, biased PGA at the board's gain", ok);
    }

    // Clock: PLL source and SYSCLK from the PLL.
    let pll = pac::RCC.pllcfgr().read();
    let cfgr = pac::RCC.cfgr().read();
    let hse = matches!(board.clock.source, ClockSource::Hse { .. });
    defmt::info!(
        "vlca: RCC PLLCFGR {=u32:#010x}, CFGR {=u32:#010x}",
        pll.0,
        cfgr.0
    );
    check(
        "PLL source and dividers",
        (pll.pllsrc() == pac::rcc::vals::Pllsrc::HSE) == hse
            && pll.pllm().to_bits() as u32 + 1 == board.clock.prediv
            && pll.plln().to_bits() as u32 == board.clock.mul,
    );
    check(
        "SYSCLK from the PLL",
        cfgr.sws() == pac::rcc::vals::Sw::PLL1_R,
    );

    // FDCAN nominal bit timing (register fields are the quanta minus one).
    let nbtp = pac::FDCAN1.nbtp().read();
    let t = board.can.timing;
    defmt::info!("vlca: FDCAN1 NBTP {=u32:#010x}", nbtp.0);
    check(
        "FDCAN bit timing",
        nbtp.nbrp() as u32 + 1 == t.prescaler as u32
            && nbtp.ntseg1() as u32 + 1 == t.tseg1 as u32
            && nbtp.ntseg2() as u32 + 1 == t.tseg2 as u32
            && nbtp.nsjw() as u32 + 1 == t.sjw as u32,
    );

    // FDCAN global filter: non-matching standard and extended frames and remote frames
    // rejected (ANFS = ANFE = 0b11, RRFS = RRFE = 1), so only the acceptance filters pass.
    let gfc = pac::FDCAN1.rxgfc().read();
    defmt::info!("vlca: FDCAN1 RXGFC {=u32:#010x}", gfc.0);
    check(
        "FDCAN rejects what no filter accepts",
        gfc.anfs().to_bits() == 0b11 && gfc.anfe().to_bits() == 0b11 && gfc.rrfs() && gfc.rrfe(),
    );

    // The over-current cut: DAC3 at the board's code on both channels, internal mode, HFSEL
    // for a clock above 160 MHz; each phase's comparator enabled on INP0 against DACA, not
    // inverted, at the board's hysteresis, and low now (the bridge is off, so no current: a
    // high output here means a threshold below the zero-current level, and a break that would
    // never let MOE set); TIM1_AF1 with exactly those comparators into the break and no BKIN.
    let dac = pac::DAC3;
    let (dcr, mcr) = (dac.cr().read(), dac.mcr().read());
    let code = board.over_current_dac_code();
    let dor = [dac.dor(0).read().dor(), dac.dor(1).read().dor()];
    defmt::info!(
        "vlca: DAC3 CR {=u32:#010x} MCR {=u32:#010x} DOR {} {} (code {} = {} V, cut at {} A)",
        dcr.0,
        mcr.0,
        dor[0],
        dor[1],
        code,
        board.over_current_threshold_v(),
        board.over_current.limit_a
    );
    use pac::dac::vals::Mode;
    check(
        "DAC3 threshold (both channels, internal, HFSEL)",
        (0..2).all(|ch| dcr.en(ch) && !dcr.ten(ch) && mcr.mode(ch) == Mode::NORMAL_INT_BUFDIS)
            && mcr.hfsel() == 0b10
            && dor == [code, code],
    );
    let oc = &board.over_current;
    let hyst = crate::over_current::hysteresis(oc.hysteresis_mv);
    for &n in &oc.comparators {
        let Some(c) = crate::over_current::comp(n) else {
            check("COMP of the board data exists", false);
            continue;
        };
        let csr = c.csr().read();
        defmt::info!("vlca: COMP{} CSR {=u32:#010x}", n, csr.0);
        use pac::comp::vals::{Inm, Polarity};
        check(
            "COMP enabled on INP0 against DAC3, not inverted, locked",
            csr.en()
                && !csr.inpsel()
                && csr.inmsel() == Inm::DACA
                && csr.polarity() == Polarity::NOT_INVERTED
                && csr.hyst() == hyst
                && csr.lock(),
        );
        check("COMP low at zero current", !csr.value());
    }
    // The op-amp inputs' zero-current levels, measured at boot: the threshold above assumes
    // them (an input far below it would leave the cut far above its limit, undetected).
    let z = crate::over_current::vinp_zeros_v(board);
    defmt::info!(
        "vlca: op-amp input zeros U {} V {} W {} V (the threshold assumes {} ± {} V)",
        z[0],
        z[1],
        z[2],
        board.current.nominal_zero_v,
        board.vinp_zero_tolerance_v()
    );
    check(
        "op-amp inputs at the threshold's zero level",
        board.vinp_zeros_ok(z),
    );
    let af1 = pac::TIM1.af1().read();
    defmt::info!("vlca: TIM1 AF1 {=u32:#010x}", af1.0);
    let wanted = |i: usize| oc.comparators.iter().any(|&n| usize::from(n) == i + 1);
    check(
        "TIM1 break from the comparators, not BKIN",
        !af1.bkine()
            && (0..4).all(|i| af1.bkcmpe(i) == wanted(i))
            && (0..4).all(|i| af1.bkcmpp(i) == pac::timer::vals::Bkinp::NOT_INVERTED),
    );
    check("TIM1 no break pending", !pac::TIM1.sr().read().bif(0));

    // The index capture on TIM4 CH3 (input on TI3, enabled), when the board has an index.
    if board.motor_index.is_some() {
        let ccmr = pac::TIM4.ccmr_input(1).read();
        let ccer = pac::TIM4.ccer().read();
        check(
            "TIM4 CH3 captures the index",
            ccmr.ccs(0) == pac::timer::vals::CcmrInputCcs::TI4 && ccer.cce(2) && !ccer.ccp(2),
        );
    }

    // The injected sequences hold the currents alone (ADC1 one rank, ADC2 two) and only ADC2's
    // end of sequence interrupts; no regular-conversion interrupt on ADC1; each slow input's
    // ADC1 channel (from the board data's pin and chip) carries the board data's sample time.
    let (j1, j2) = (pac::ADC1.jsqr().read(), pac::ADC2.jsqr().read());
    let (ie1, ie2) = (pac::ADC1.ier().read(), pac::ADC2.ier().read());
    check(
        "ADC injected: currents only, ADC2 interrupts",
        j1.jl() == 0
            && j2.jl() == 1
            && !ie1.jeosie()
            && ie2.jeosie()
            && !ie1.eocie()
            && !ie1.eosie(),
    );
    let (smpr1, smpr2) = (pac::ADC1.smpr().read(), pac::ADC1.smpr2().read());
    let slow_ok = board
        .analog
        .iter()
        .filter(|a| a.conversion == Conversion::Regular)
        .all(|a| {
            let st = crate::sample_time(a.sample);
            match a
                .pin
                .and_then(|p| board.chip.adc1_channel(p))
                .map(usize::from)
            {
                Some(ch) if ch <= 9 => smpr1.smp(ch) == st,
                Some(ch) if ch <= 18 => smpr2.smp(ch - 10) == st,
                _ => false,
            }
        });
    check(
        "ADC1 slow inputs: the board's channels and sample times",
        slow_ok,
    );

    // ADC clock prescaler (42.5 MHz) and the slow inputs' sample times.
    let ccr = pac::ADC12_COMMON.ccr().read();
    defmt::info!(
        "vlca: ADC12 CCR {=u32:#010x}, ADC1 SMPR1 {=u32:#010x} SMPR2 {=u32:#010x}",
        ccr.0,
        pac::ADC1.smpr().read().0,
        pac::ADC1.smpr2().read().0
    );
    if all {
        defmt::info!("vlca: readback: every check ok");
    } else {
        defmt::error!("vlca: readback: a register differs from the board data");
    }
    all
}
