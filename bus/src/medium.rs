//! What a lockstep runner calls to carry frames between its cores: once per frame sent, once
//! per frame delivered, once per cycle. Every medium (the instant broadcast bus, the arbitrated
//! CAN bus) and every layer around one (the fault layer, the load accounting) is a [`Medium`].

use std::time::Duration;

use cmor_protocol::Frame;

use crate::FrameSource;

/// A frame that has crossed a medium: every node but its sender hears it, at `at`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Carried {
    /// The frame, as it was sent.
    pub frame: Frame,
    /// Who sent it: every other node hears it.
    pub source: FrameSource,
    /// When it has crossed (its last bit, on the arbitrated bus).
    pub at: Duration,
}

/// A broadcast medium driven by a virtual clock.
///
/// A runner's cycle: [`Medium::advance_to`] the cycle's time; then, until a batch delivers
/// nothing, the cores' frames [`Medium::send`] and [`Medium::deliver`] until it returns `None`
/// (the end of a batch: the medium waits for the cores' answers); then [`Medium::end_cycle`].
pub trait Medium {
    /// A node puts a frame on the medium at `at`.
    fn send(&mut self, source: FrameSource, frame: Frame, at: Duration);

    /// Time has come to `now`: whatever the medium held back until then goes out. Called once
    /// per cycle, before its deliveries.
    fn advance_to(&mut self, _now: Duration) {}

    /// The next frame to cross the medium no later than `until`; `None` at the end of a batch
    /// (a delivery round on the instant bus, one frame on the arbitrated one) or when nothing
    /// more crosses before `until`.
    fn deliver(&mut self, until: Duration) -> Option<Carried>;

    /// Whether each batch is a delivery round, all of whose frames were queued at once (the
    /// instant bus), rather than one frame at its own time (the arbitrated bus).
    fn delivers_in_rounds(&self) -> bool;

    /// The cycle is over; `tracking` when the controller was tracking in it.
    fn end_cycle(&mut self, _tracking: bool) {}

    /// Frames the medium has carried so far.
    fn frames_carried(&self) -> u64;
}
