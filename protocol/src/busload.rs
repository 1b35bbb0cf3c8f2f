//! Worst-case bus load: frame lengths with bit stuffing, classic CAN and CAN FD.
//!
//! Classic CAN 2.0A, `n` data bytes (Davis, Burns, Bril, Lukkien, "Controller Area Network
//! (CAN) schedulability analysis: Refuted, revisited and revised", Real-Time Systems 35, 2007,
//! eq. 1 with g = 34): `8n + 47 + floor((34 + 8n - 1) / 4)` bits, the 47 including the 3-bit
//! interframe space.
//!
//! CAN FD with an 11-bit id (field lengths from ISO 11898-1:2015), an upper bound:
//! - nominal rate: SOF, id 11, RRS, IDE, FDF, res, BRS = 17 bits, at most 4 dynamic stuff bits
//!   (`floor((17 - 1) / 4)`), then CRC delimiter, ACK, ACK delimiter, EOF 7 and IFS 3 = 13 bits.
//!   BRS and the CRC delimiter straddle the rate switch; both are counted at the slow rate.
//! - data rate: ESI + DLC = 5 bits, `8n` data bits, at most `ceil((5 + 8n) / 4)` dynamic stuff
//!   bits (a run may start in the arbitration phase, so the first may come after one bit), the
//!   4-bit stuff count, the CRC (17 bits up to 16 bytes, else 21) and its fixed stuff bits
//!   (6, else 7: one before the stuff count and one after every 4 bits).

use crate::message::{encode, EncodeError, Message, Telemetry, TelemetrySlot, TelemetrySnapshot};
use crate::types::{NodeId, NodeStatus};

/// Worst-case stuffed length of a classic CAN 2.0A frame with `n` data bytes, in bits
/// (interframe space included).
pub const fn classic_frame_bits(n: u32) -> u32 {
    8 * n + 47 + (34 + 8 * n - 1) / 4
}

/// Worst-case bit counts of a CAN FD frame (11-bit id, bit-rate switch on).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FdBits {
    /// Bits at the nominal (arbitration) rate.
    pub nominal: u32,
    /// Bits at the data rate.
    pub data: u32,
}

/// Worst-case stuffed bit counts of a CAN FD frame with `n` data bytes (a valid FD length).
pub const fn fd_frame_bits(n: u32) -> FdBits {
    let nominal = 17 + (17 - 1) / 4 + 13;
    let dynamic = 5 + 8 * n;
    let stuff = dynamic.div_ceil(4);
    let (crc, fixed) = if n <= 16 { (17, 6) } else { (21, 7) };
    FdBits {
        nominal,
        data: dynamic + stuff + 4 + crc + fixed,
    }
}

/// A bus configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Bus {
    /// Nominal (arbitration) bit rate, bit/s.
    pub nominal_bps: u32,
    /// Data-phase bit rate, bit/s (equal to nominal for classic CAN).
    pub data_bps: u32,
    /// CAN FD framing with bit-rate switch.
    pub fd: bool,
}

/// Classic CAN at 1 Mbit/s.
pub const CLASSIC_1M: Bus = Bus {
    nominal_bps: 1_000_000,
    data_bps: 1_000_000,
    fd: false,
};

/// CAN FD at 1 Mbit/s nominal, 5 Mbit/s data.
pub const FD_1M_5M: Bus = Bus {
    nominal_bps: 1_000_000,
    data_bps: 5_000_000,
    fd: true,
};

impl Bus {
    /// Worst-case time on the wire of a frame with `len` data bytes, ns (rounded up).
    pub fn frame_ns(&self, len: usize) -> u64 {
        let n = len as u32;
        let ns = |bits: u32, bps: u32| (u64::from(bits) * 1_000_000_000).div_ceil(u64::from(bps));
        if self.fd {
            let b = fd_frame_bits(n);
            ns(b.nominal, self.nominal_bps) + ns(b.data, self.data_bps)
        } else {
            ns(classic_frame_bits(n), self.nominal_bps)
        }
    }
}

/// Which telemetry frame each node sends per cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TelemetryChoice {
    /// The 8-byte multiplexed [`Message::Telemetry`] (classic or FD framing).
    Fast,
    /// The 32-byte [`Message::TelemetryFd`] with every field (FD only).
    Full,
    /// `TelemetryFd` and the fast `Telemetry` on alternate cycles (FD only): the fast fields
    /// every cycle, every field every other cycle.
    Alternate,
}

/// The load of one control cycle: every node commanded through group setpoints and sending
/// one telemetry frame, plus heartbeats averaged over the cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleLoad {
    /// Actuators on the bus.
    pub nodes: u32,
    /// Group-setpoint frames per cycle (`ceil(nodes / 4)`).
    pub group_frames: u32,
    /// Bytes of one group-setpoint frame, as encoded.
    pub group_len: usize,
    /// Bytes of one telemetry frame, as encoded (the larger one for `Alternate`).
    pub telemetry_len: usize,
    /// Worst-case telemetry time per node per cycle, ns (averaged for `Alternate`).
    pub telemetry_ns: u64,
    /// Bytes of one heartbeat, as encoded.
    pub heartbeat_len: usize,
    /// Worst-case bus time per cycle, ns (heartbeats averaged).
    pub busy_ns: u64,
    /// Cycle period, ns.
    pub period_ns: u64,
}

impl CycleLoad {
    /// Worst-case load as a fraction of the bus time.
    pub fn load(&self) -> f32 {
        self.busy_ns as f32 / self.period_ns as f32
    }
}

/// Computes the cycle load from the sizes of frames the encoder really produces.
pub fn cycle_load(
    bus: &Bus,
    nodes: u32,
    telemetry: TelemetryChoice,
    cycle_hz: u32,
    heartbeat_hz: u32,
) -> Result<CycleLoad, EncodeError> {
    let n1 = NodeId::actuator(1).ok_or(EncodeError::BadAddress)?;
    let group = encode(
        NodeId::BROADCAST,
        &Message::GroupSetpoint {
            group: 0,
            values: [0; 4],
        },
        bus.fd,
    )?;
    let fast = encode(
        n1,
        &Message::Telemetry(Telemetry {
            force_n: 0.0,
            joint_pos_rad: 0.0,
            joint_vel_rad_s: 0.0,
            slot: TelemetrySlot::Sequence(0),
        }),
        bus.fd,
    )?;
    let (telemetry_len, telemetry_ns) = match telemetry {
        TelemetryChoice::Fast => (fast.len(), bus.frame_ns(fast.len())),
        TelemetryChoice::Full | TelemetryChoice::Alternate => {
            let full = encode(
                n1,
                &Message::TelemetryFd(TelemetrySnapshot::default()),
                bus.fd,
            )?;
            let full_ns = bus.frame_ns(full.len());
            let ns = if telemetry == TelemetryChoice::Full {
                full_ns
            } else {
                (full_ns + bus.frame_ns(fast.len())).div_ceil(2)
            };
            (full.len(), ns)
        }
    };
    let hb = encode(
        n1,
        &Message::Heartbeat {
            status: NodeStatus::default(),
            bench: false,
            uptime_ms: 0,
            instance: 0,
        },
        bus.fd,
    )?;
    let group_frames = nodes.div_ceil(4);
    let period_ns = 1_000_000_000 / u64::from(cycle_hz.max(1));
    let per_cycle =
        u64::from(group_frames) * bus.frame_ns(group.len()) + u64::from(nodes) * telemetry_ns;
    // Heartbeats: nodes * heartbeat_hz frames per second, averaged over the cycles.
    let hb_ns = u64::from(nodes) * u64::from(heartbeat_hz) * bus.frame_ns(hb.len())
        / u64::from(cycle_hz.max(1));
    Ok(CycleLoad {
        nodes,
        group_frames,
        group_len: group.len(),
        telemetry_len,
        telemetry_ns,
        heartbeat_len: hb.len(),
        busy_ns: per_cycle + hb_ns,
        period_ns,
    })
}

/// The largest number of actuators (at most 15, the node-id space) whose cycle load stays
/// under `limit`.
pub fn max_nodes(
    bus: &Bus,
    telemetry: TelemetryChoice,
    cycle_hz: u32,
    heartbeat_hz: u32,
    limit: f32,
) -> Result<u32, EncodeError> {
    let mut best = 0;
    for n in 1..=u32::from(NodeId::MAX) {
        if cycle_load(bus, n, telemetry, cycle_hz, heartbeat_hz)?.load() < limit {
            best = n;
        }
    }
    Ok(best)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classic_formula_known_values() {
        // 8 bytes: 64 + 47 + floor(97 / 4) = 135 bits (Davis et al. 2007, Table 1: 135).
        assert_eq!(classic_frame_bits(8), 135);
        assert_eq!(classic_frame_bits(0), 55);
    }

    #[test]
    fn fd_formula_known_values() {
        assert_eq!(fd_frame_bits(8).nominal, 34);
        // 8 bytes: 5 + 64 + 18 + 4 + 17 + 6 = 114.
        assert_eq!(fd_frame_bits(8).data, 114);
        // 32 bytes: 5 + 256 + 66 + 4 + 21 + 7 = 359.
        assert_eq!(fd_frame_bits(32).data, 359);
        assert_eq!(FD_1M_5M.frame_ns(8), 34_000 + 22_800);
    }

    #[test]
    fn goals_met_with_real_frame_sizes() {
        // docs/protocol.md "Bus load": >= 4 actuators at 1 kHz on classic 1 Mbit/s under 80 %, >= 8
        // on FD 5 Mbit/s.
        let c4 = cycle_load(&CLASSIC_1M, 4, TelemetryChoice::Fast, 1000, 10).unwrap();
        assert_eq!((c4.group_len, c4.telemetry_len), (8, 8));
        assert_eq!(c4.group_frames, 1);
        // 5 frames of 135 bits + 4 heartbeats of 8 bytes (64 + 47 + 24 = 135 bits) at 10 Hz.
        assert_eq!(c4.heartbeat_len, 8);
        assert_eq!(c4.busy_ns, 5 * 135_000 + 4 * 10 * 135_000 / 1000);
        assert!(c4.load() < 0.8, "{}", c4.load());
        let max = max_nodes(&CLASSIC_1M, TelemetryChoice::Fast, 1000, 10, 0.8).unwrap();
        assert!(max >= 4);
        let fd8 = cycle_load(&FD_1M_5M, 8, TelemetryChoice::Fast, 1000, 10).unwrap();
        assert!(fd8.load() < 0.8, "{}", fd8.load());
        let fd_max = max_nodes(&FD_1M_5M, TelemetryChoice::Fast, 1000, 10, 0.8).unwrap();
        assert!(fd_max >= 8);
        // Every field every other cycle, fast fields every cycle: still 8 under 80 % on FD.
        let alt8 = cycle_load(&FD_1M_5M, 8, TelemetryChoice::Alternate, 1000, 10).unwrap();
        assert_eq!(alt8.telemetry_len, 32);
        assert!(alt8.load() < 0.8, "{}", alt8.load());
        assert_eq!(
            encode(
                NodeId::actuator(1).unwrap(),
                &Message::TelemetryFd(TelemetrySnapshot::default()),
                false
            ),
            Err(EncodeError::NeedsFd)
        );
    }

    /// The bits of a classic data frame from SOF to the end of the CRC (the stuffed region).
    fn classic_stuffed_region(id: u16, data: &[u8]) -> std::vec::Vec<bool> {
        let mut bits = std::vec::Vec::new();
        bits.push(false); // SOF
        for i in (0..11).rev() {
            bits.push((id >> i) & 1 == 1);
        }
        bits.extend([false, false, false]); // RTR, IDE, r0
        for i in (0..4).rev() {
            bits.push((data.len() >> i) & 1 == 1);
        }
        for b in data {
            for i in (0..8).rev() {
                bits.push((b >> i) & 1 == 1);
            }
        }
        // CRC-15 (polynomial 0x4599) over SOF..data, sent MSB first.
        let mut crc: u16 = 0;
        for &b in &bits {
            let next = b ^ ((crc >> 14) & 1 == 1);
            crc = (crc << 1) & 0x7FFF;
            if next {
                crc ^= 0x4599;
            }
        }
        for i in (0..15).rev() {
            bits.push((crc >> i) & 1 == 1);
        }
        bits
    }

    /// Stuff bits the transmitter inserts into `bits` (after five equal bits, stuff bits count).
    fn stuff_bits(bits: &[bool]) -> u32 {
        let mut count = 0;
        let mut run = 0;
        let mut last = None;
        for &b in bits {
            if Some(b) == last {
                run += 1;
            } else {
                run = 1;
                last = Some(b);
            }
            if run == 5 {
                count += 1;
                last = Some(!b);
                run = 1;
            }
        }
        count
    }

    fn classic_bits_on_wire(id: u16, data: &[u8]) -> u32 {
        let region = classic_stuffed_region(id, data);
        region.len() as u32 + stuff_bits(&region) + 13
    }

    #[test]
    fn classic_formula_bounds_real_bit_streams() {
        // Exhaustive over every id with 0 and 1 data bytes: the formula is an upper bound, and
        // the worst real frame comes within 4 bits of it (the CRC bits cannot all be adversarial,
        // so the formula is slightly pessimistic).
        for n in 0..=1usize {
            let mut worst = 0;
            for id in 0..=0x7FFu16 {
                for byte in 0..(if n == 0 { 1 } else { 256 }) {
                    let data = [byte as u8; 1];
                    worst = worst.max(classic_bits_on_wire(id, &data[..n]));
                }
            }
            let bound = classic_frame_bits(n as u32);
            assert!(worst <= bound, "n={n}: {worst} > {bound}");
            assert!(
                worst + 4 >= bound,
                "n={n}: bound {bound} is loose (worst {worst})"
            );
        }
        // Pseudo-random frames of every length, and the encoder's own frames.
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let bytes = x.to_le_bytes();
            let n = (x >> 59) as usize % 9;
            let id = (x >> 40) as u16 & 0x7FF;
            let bits = classic_bits_on_wire(id, &bytes[..n]);
            assert!(bits <= classic_frame_bits(n as u32));
        }
        let l = cycle_load(&CLASSIC_1M, 4, TelemetryChoice::Fast, 1000, 10).unwrap();
        assert_eq!(l.telemetry_len, 8);
        let frame = encode(
            NodeId::actuator(1).unwrap(),
            &Message::Telemetry(Telemetry::from_snapshot(&TelemetrySnapshot::default(), 0)),
            false,
        )
        .unwrap();
        let real = classic_bits_on_wire(frame.id().raw(), frame.data());
        assert!(real <= classic_frame_bits(frame.len() as u32));
    }
}
