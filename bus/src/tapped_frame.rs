//! A frame as a tap saw it cross a bus, for recordings and observers.

use std::time::Duration;

use cmor_protocol::Frame;

use crate::{BusKind, FrameSource};

/// A frame as it crossed a bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TappedFrame {
    /// The bus it crossed.
    pub bus: BusKind,
    /// Who sent it.
    pub source: FrameSource,
    /// When, on the run's clock.
    pub at: Duration,
    /// The frame.
    pub frame: Frame,
}
