//! The register-level check: after init, the registers that carry the board data are read
//! back and compared with what [`BoardConfig`] asks for, one defmt line each, `ok` or
//! `MISMATCH`. `docs/flashing.md`'s bring-up checklist starts by reading this report; a
//! mismatch means the HAL or the glue did not program what the host tests validated.

use embassy_stm32::pac;
use vlca_board_config::{BoardConfig, ClockSource};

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
