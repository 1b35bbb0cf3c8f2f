//! Several update sessions on one bus sharing their data blocks (feature `std`): the stream
//! that `vlca flash --bus` (`vlca_host::update`) sends, and that the simulator's several-node
//! figures (`vlca_sim::update::FleetRig`) drive too, so that both measure one algorithm.
//!
//! While every open session wants the same block and every node's window grants it, the block
//! goes out once, broadcast (`UpdateData` to node 0). A node that lost a block or whose window
//! is still closed (its page is being written) is waited for up to a hold time, then served
//! alone (addressed blocks) until it catches up, while the others wait.

use std::vec::Vec;

use crate::update_host::HostUpdate;
use crate::{CanFrame, NodeId};

/// How the sessions share the stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sharing {
    /// Broadcast the blocks every node wants; false sends every block to each node.
    pub broadcast: bool,
    /// How long a node whose window is open waits for the others' windows before it is
    /// served alone, µs: longer than a page write (43 ms on the STM32G4).
    pub hold_us: u64,
}

/// The next frame of the shared stream of `sessions` at `now_us`: control frames first, then
/// a broadcast block when every open session wants it and may have it, else the block of the
/// node furthest behind, else a resend to a silent node. `held_since` is the caller's state
/// of the hold (start with `None`).
pub fn next_shared_frame(
    sessions: &mut [HostUpdate],
    now_us: u64,
    held_since: &mut Option<u64>,
    sharing: Sharing,
) -> Option<CanFrame> {
    for h in sessions.iter_mut() {
        if let Some(f) = h.take_control(now_us) {
            return Some(f);
        }
    }
    let open: Vec<usize> = (0..sessions.len())
        .filter(|&i| !sessions[i].finished())
        .collect();
    let first = *open.first()?;
    let want = sessions[first].wanted_block();
    let same = want.is_some() && open.iter().all(|&i| sessions[i].wanted_block() == want);
    let granted = open
        .iter()
        .filter(|&&i| sessions[i].granted_block().is_some())
        .count();
    if sharing.broadcast && open.len() > 1 && same && granted > 0 {
        let m = want?;
        if granted == open.len() {
            *held_since = None;
            let f = sessions[first].block_frame(m, NodeId::BROADCAST);
            for &i in &open {
                sessions[i].sent_block(m);
            }
            return f;
        }
        // Some windows are still closed (their page is being written): wait for them a while.
        let since = *held_since.get_or_insert(now_us);
        if now_us.saturating_sub(since) < sharing.hold_us {
            return open.iter().find_map(|&i| {
                if sessions[i].granted_block().is_none() {
                    sessions[i].poll_silence(now_us)
                } else {
                    None
                }
            });
        }
    } else {
        *held_since = None;
    }
    // The granted node furthest behind, alone.
    if let Some(&i) = open
        .iter()
        .filter(|&&i| sessions[i].granted_block().is_some())
        .min_by_key(|&&i| sessions[i].granted_block())
    {
        let h = &mut sessions[i];
        let b = h.granted_block()?;
        let f = h.block_frame(b, h.node());
        h.sent_block(b);
        return f;
    }
    open.iter().find_map(|&i| sessions[i].poll_silence(now_us))
}
