//! What a real-time driver sends and receives frames through: a SocketCAN port, or — for runs
//! on one host without CAN — an in-process broadcast bus between threads ([`crate::ThreadBus`]).

use std::time::Duration;

use cmor_protocol::Frame;

use crate::socketcan::{Received, SocketCanError, SocketCanPort};

/// Why a frame could not be sent or received.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The SocketCAN port's error.
    #[error(transparent)]
    SocketCan(#[from] SocketCanError),
    /// Every other node has left the in-process bus.
    #[error("{bus}: every other node has left the in-process bus")]
    Disconnected {
        /// The bus's name.
        bus: String,
    },
}

/// A bus endpoint a driver thread and its reader thread share.
pub trait FrameTransport: Send + Sync + std::fmt::Debug {
    /// The bus's name, for messages.
    fn name(&self) -> &str;
    /// Put one frame on the bus.
    fn send(&self, frame: &Frame) -> Result<(), TransportError>;
    /// The next frame, or `None` after `timeout`.
    fn receive(&self, timeout: Duration) -> Result<Option<Received>, TransportError>;
}

impl FrameTransport for SocketCanPort {
    fn name(&self) -> &str {
        self.interface()
    }

    fn send(&self, frame: &Frame) -> Result<(), TransportError> {
        Ok(SocketCanPort::send(self, frame)?)
    }

    fn receive(&self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        Ok(SocketCanPort::receive(self, timeout)?)
    }
}
