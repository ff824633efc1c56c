//! A frame as a tap saw it cross a bus, for recordings and observers.

use std::time::Duration;

use cmor_protocol::Frame;

use crate::{BusKind, FrameSource};

/// A frame as it crossed a bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TappedFrame {
    pub bus: BusKind,
    pub source: FrameSource,
    pub at: Duration,
    pub frame: Frame,
}
