//! Security checks (`docs/reliability.md`, "Security"), through real frames into the firmware node:
//!
//! - every parameter write is range-checked: a value just outside the protocol range, NaN and
//!   the infinities are refused with `OutOfRange` and change nothing; read-only parameters
//!   answer `ReadOnly`; in-range values are accepted while disabled;
//! - persistence needs the unlock sequence: no write ever raises a save request by itself, a
//!   `ParamSave` with any key but `PARAM_SAVE_KEY` answers `Locked` and raises none, and only the
//!   right key raises exactly one;
//! - a node ignores parameter writes and saves addressed to another node id;
//! - the node reports the protocol hash the host compares (`VersionQuery`).

use vlca_firmware::{Config, CurrentSample, ForceSample, Instant, Node};
use vlca_protocol::{
    decode, encode, Message, NodeId, ParamId, ParamStatus, PARAMS, PARAM_ACK_SAVE_ID,
    PARAM_SAVE_KEY, PROTOCOL_HASH,
};

struct Rig {
    node: Node,
    id: NodeId,
    now_us: u64,
}

impl Rig {
    fn new() -> Self {
        let node = Node::new(Config::default());
        let id = NodeId::actuator(node.config().node_id).expect("actuator id");
        let mut r = Self {
            node,
            id,
            now_us: 0,
        };
        r.period();
        r
    }

    fn period(&mut self) {
        for _ in 0..20 {
            self.now_us += 50;
            self.node.current_step(
                Instant::from_micros(self.now_us),
                &CurrentSample {
                    bus_v: 48.0,
                    ..CurrentSample::default()
                },
            );
        }
        self.node.force_step(
            Instant::from_micros(self.now_us),
            &ForceSample {
                bus_v: 48.0,
                housing_temp_c: 25.0,
                ..ForceSample::default()
            },
        );
        while self.node.poll_tx().is_some() {}
    }

    /// Sends `msg` to `to` and returns the acknowledgements the node sent.
    fn send_to(&mut self, to: NodeId, msg: &Message) -> Vec<(u8, ParamStatus, f32)> {
        let f = encode(to, msg, false).expect("encodes");
        self.node
            .handle_frame(Instant::from_micros(self.now_us), &f);
        let mut acks = Vec::new();
        while let Some(f) = self.node.poll_tx() {
            if let Ok((_, Message::ParamAck { id, status, value })) = decode(&f) {
                acks.push((id, status, value));
            }
        }
        acks
    }

    fn write(&mut self, id: ParamId, value: f32) -> ParamStatus {
        let me = self.id;
        let acks = self.send_to(
            me,
            &Message::ParamWrite {
                id: id.number(),
                value,
            },
        );
        assert_eq!(acks.len(), 1, "{id}: one acknowledgement per write");
        assert_eq!(acks[0].0, id.number());
        acks[0].1
    }
}

fn outside(lo: f32, hi: f32) -> [f32; 2] {
    let step = |x: f32| (x.abs() * 1e-3).max(1e-3);
    [lo - step(lo), hi + step(hi)]
}

#[test]
fn every_parameter_write_is_range_checked() {
    let mut r = Rig::new();
    let mut checked = 0;
    for info in PARAMS.iter() {
        let before = r.node.read_param(info.id);
        let bad: Vec<f32> = outside(info.min, info.max)
            .into_iter()
            .chain([f32::NAN, f32::INFINITY, f32::NEG_INFINITY])
            .collect();
        for v in bad {
            let s = r.write(info.id, v);
            let want = if info.read_only {
                ParamStatus::ReadOnly
            } else {
                ParamStatus::OutOfRange
            };
            assert_eq!(s, want, "{} = {v}", info.name);
            assert_eq!(
                r.node.read_param(info.id).to_bits(),
                before.to_bits(),
                "{} changed by a refused write",
                info.name
            );
            checked += 1;
        }
        assert!(!r.node.take_save_request(), "a write raised a save request");
    }
    assert!(checked >= 5 * PARAMS.len());
    // In-range values are accepted while disabled (a few that every configuration allows).
    for (id, v) in [
        (ParamId::ForceKp, 3.5),
        (ParamId::CurrentLimitA, 20.0),
        (ParamId::WatchdogTimeoutS, 0.1),
    ] {
        assert_eq!(r.write(id, v), ParamStatus::Accepted, "{id} = {v}");
        assert!((r.node.read_param(id) - v).abs() < 1e-3);
    }
    assert!(!r.node.take_save_request(), "writes alone never persist");
}

#[test]
fn persistence_needs_the_unlock_key() {
    let mut r = Rig::new();
    let me = r.id;
    let wrong = [
        0,
        u32::MAX,
        PARAM_SAVE_KEY ^ 1,
        PARAM_SAVE_KEY.wrapping_add(1),
        PARAM_SAVE_KEY.swap_bytes(),
        PARAM_SAVE_KEY.rotate_left(8),
    ];
    for key in wrong.into_iter().filter(|k| *k != PARAM_SAVE_KEY) {
        let acks = r.send_to(me, &Message::ParamSave { key });
        assert_eq!(
            acks,
            vec![(PARAM_ACK_SAVE_ID, ParamStatus::Locked, 0.0)],
            "key {key:#x}"
        );
        assert!(!r.node.take_save_request(), "key {key:#x} unlocked a save");
    }
    // Another node's save with the right key is not ours.
    let other = NodeId::actuator(if me.raw() == 2 { 3 } else { 2 }).expect("id");
    assert!(r
        .send_to(
            other,
            &Message::ParamSave {
                key: PARAM_SAVE_KEY
            }
        )
        .is_empty());
    assert!(!r.node.take_save_request());
    let acks = r.send_to(
        me,
        &Message::ParamSave {
            key: PARAM_SAVE_KEY,
        },
    );
    assert_eq!(acks, vec![(PARAM_ACK_SAVE_ID, ParamStatus::Accepted, 0.0)]);
    assert!(r.node.take_save_request(), "the right key requests a save");
    assert!(!r.node.take_save_request(), "one request per save");
}

#[test]
fn writes_to_another_node_are_ignored() {
    let mut r = Rig::new();
    let other = NodeId::actuator(if r.id.raw() == 2 { 3 } else { 2 }).expect("id");
    let before = r.node.read_param(ParamId::ForceKp);
    let acks = r.send_to(
        other,
        &Message::ParamWrite {
            id: ParamId::ForceKp.number(),
            value: 2.0,
        },
    );
    assert!(acks.is_empty());
    assert_eq!(r.node.read_param(ParamId::ForceKp), before);
}

#[test]
fn the_node_reports_its_protocol_hash() {
    let mut r = Rig::new();
    let f = encode(r.id, &Message::VersionQuery, false).expect("encodes");
    r.node.handle_frame(Instant::from_micros(r.now_us), &f);
    let mut hash = None;
    while let Some(f) = r.node.poll_tx() {
        if let Ok((_, Message::VersionReply { protocol_hash, .. })) = decode(&f) {
            hash = Some(protocol_hash);
        }
    }
    assert_eq!(hash, Some(PROTOCOL_HASH));
}
