//! What a real-time driver sends and receives frames through: a SocketCAN port, or — for runs
//! on one host without CAN — an in-process broadcast bus between threads ([`crate::ThreadBus`]).

use std::time::Duration;

use cmor_protocol::Frame;

use crate::socketcan::{Received, SocketCanError, SocketCanPort};

#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error(transparent)]
    SocketCan(#[from] SocketCanError),
    #[error("{bus}: every other node has left the in-process bus")]
    Disconnected { bus: String },
}

/// A bus endpoint a driver thread and its reader thread share.
pub trait FrameTransport: Send + Sync + std::fmt::Debug {
    fn name(&self) -> &str;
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
