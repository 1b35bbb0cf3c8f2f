//! Firmware update over the bus: the enumerations of the update messages (kinds 0x40..=0x47 of
//! [`crate::table`]) and the constants of the transfer.
//!
//! A session (docs/protocol.md, "Firmware update"): `UpdateBegin` (image length, chip, protocol
//! hash) opens it on a disabled node; the host then streams the *transfer*, the 64-byte Ed25519
//! signature followed by the sealed image, in numbered blocks (`UpdateData`, 6 bytes a classic
//! frame, or `UpdateDataFd`, 62 bytes a CAN FD frame), never more than the window the node's
//! last `UpdateAck` granted; `UpdateCommit` (the image's CRC-32) ends it, and the node answers
//! with an `UpdateReport`. `UpdateControl` aborts, asks for a report, or confirms a trial boot.
//! `UpdateResume` (image length, the header's CRC-32) continues a session that ended without a
//! commit from the last page the node wrote, instead of block 0.
//!
//! Every outcome is an [`UpdateStatus`] with a stable number: the update messages carry their
//! own status, apart from the fault codes and parameter statuses.

/// Bytes of the Ed25519 signature that opens every transfer (RFC 8032 §5.1.6).
pub const SIGNATURE_LEN: usize = 64;
/// Image bytes carried by one classic `UpdateData` block (8 bytes less the 2-byte sequence).
pub const CLASSIC_BLOCK_LEN: usize = 6;
/// Image bytes carried by one `UpdateDataFd` block (64 bytes less the 2-byte sequence).
pub const FD_BLOCK_LEN: usize = 62;
/// Largest image an `UpdateBegin` can announce (its `image_len` field has 24 bits).
pub const MAX_IMAGE_LEN: u32 = (1 << 24) - 1;

use crate::types::wire_enum;

wire_enum! {
    /// The outcome of an update request, carried by `UpdateAck` and `UpdateReport`. The numbers
    /// are stable: hosts and logs keep them.
    pub enum UpdateStatus {
        /// Accepted.
        Ok = 0 => "ok",
        /// `UpdateBegin` refused: the node is not disabled or ready (enabled, calibrating,
        /// stopping, or in a fault).
        NotDisabled = 1 => "not_disabled",
        /// The node has no update storage (its board did not configure one).
        NotSupported = 2 => "not_supported",
        /// The image was built for another chip (the begin's or the header's chip).
        WrongChip = 3 => "wrong_chip",
        /// The image speaks another protocol definition (the begin's or the header's hash).
        WrongProtocol = 4 => "wrong_protocol",
        /// The image does not fit the node's active partition.
        TooLarge = 5 => "too_large",
        /// The transfer's signature is all zero: an image that was never signed.
        Unsigned = 6 => "unsigned",
        /// The image header is missing, malformed, or its length differs from the begin's.
        BadHeader = 7 => "bad_header",
        /// The signature does not verify with the node's public key.
        BadSignature = 8 => "bad_signature",
        /// The CRC-32 of the received image differs from its header's or the commit's.
        CrcMismatch = 9 => "crc_mismatch",
        /// A block the node already has (a retransmission after a lost acknowledgement).
        StaleSequence = 10 => "stale_sequence",
        /// A block after a missing one: the host goes back to the acknowledgement's sequence.
        SequenceGap = 11 => "sequence_gap",
        /// A block beyond the window the last acknowledgement granted.
        WindowOverflow = 12 => "window_overflow",
        /// No session is open (data, commit or abort without a begin).
        NoSession = 13 => "no_session",
        /// Commit before the whole transfer arrived.
        Incomplete = 14 => "incomplete",
        /// Writing the update partition failed.
        FlashError = 15 => "flash_error",
        /// The session was closed by `UpdateControl abort`.
        Aborted = 16 => "aborted",
        /// A classic block in a CAN FD session or the reverse.
        WrongBlockKind = 17 => "wrong_block_kind",
        /// A trial boot failed its self-check: the next reset rolls back.
        SelfCheckFailed = 18 => "self_check_failed",
        /// Confirm refused: no trial boot, or its self-check has not passed yet.
        NotConfirmable = 19 => "not_confirmable",
        /// The running image is a trial boot not yet confirmed: it cannot take an update.
        TrialPending = 20 => "trial_pending",
        /// A block or commit while the node is still writing or verifying: resend later.
        Busy = 21 => "busy",
        /// `UpdateResume` refused: the node retains no interrupted session of this image (none
        /// was interrupted, or a reset, a new begin or a completed update discarded it, or
        /// the length or CRC differ). The host begins again from block 0.
        NotResumable = 22 => "not_resumable",
    }
    names: 23
}

wire_enum! {
    /// Where the node's update logic stands (the `UpdateReport` message).
    pub enum UpdatePhase {
        /// No session; the running image is confirmed.
        Idle = 0 => "idle",
        /// A session is open: blocks are being received and written.
        Receiving = 1 => "receiving",
        /// The commit is being checked (CRC, signature) before the swap is marked.
        Committing = 2 => "committing",
        /// The new image is verified and marked: the next reset swaps it in.
        Marked = 3 => "marked",
        /// The running image is a trial boot waiting for its self-check or a host confirm.
        Trial = 4 => "trial",
    }
    names: 5
}

wire_enum! {
    /// The commands of `UpdateControl`. 0 is invalid, so an all-zero payload does nothing.
    pub enum UpdateCommand {
        /// Close the open session; the running image stays.
        Abort = 1 => "abort",
        /// Answer with an `UpdateReport`.
        Report = 2 => "report",
        /// Confirm a trial boot whose self-check passed (marks the boot good).
        Confirm = 3 => "confirm",
    }
    names: 4
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_stable_and_round_trip() {
        assert_eq!(UpdateStatus::Ok.number(), 0);
        assert_eq!(UpdateStatus::BadSignature.number(), 8);
        assert_eq!(UpdateStatus::WindowOverflow.number(), 12);
        assert_eq!(UpdateStatus::Busy.number(), 21);
        assert_eq!(UpdateStatus::NotResumable.number(), 22);
        for s in UpdateStatus::ALL {
            assert_eq!(UpdateStatus::from_u8(s.number()), Some(*s));
            assert_eq!(UpdateStatus::from_name(s.name()), Some(*s));
        }
        assert_eq!(UpdateStatus::from_u8(23), None);
        assert_eq!(UpdatePhase::from_u8(5), None);
        assert_eq!(UpdateCommand::from_u8(0), None);
        assert_eq!(CLASSIC_BLOCK_LEN + 2, crate::frame::MAX_CLASSIC_LEN);
        assert_eq!(FD_BLOCK_LEN + 2, crate::frame::MAX_FD_LEN);
    }
}
