//! A broadcast bus between the threads of one process, for real-time runs on a host without
//! CAN: every port but the sender receives every frame, in the order sent.

use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use cmor_protocol::Frame;

use crate::socketcan::Received;
use crate::transport::{FrameTransport, TransportError};

/// Each attached port's id and inbox.
type Inboxes = Arc<Mutex<Vec<(usize, mpsc::Sender<Frame>)>>>;

/// A broadcast bus between threads of one process: every port but the sender receives every
/// frame, in the order sent.
#[derive(Debug, Clone, Default)]
pub struct ThreadBus {
    name: String,
    ports: Inboxes,
}

/// One thread's attachment to a [`ThreadBus`].
#[derive(Debug)]
pub struct ThreadBusPort {
    bus: ThreadBus,
    id: usize,
    inbox: Mutex<mpsc::Receiver<Frame>>,
}

impl ThreadBus {
    /// A bus with no ports yet; `name` names it in errors.
    pub fn new(name: &str) -> Self {
        Self { name: name.to_string(), ports: Arc::default() }
    }

    /// A new port: it hears every frame the other ports send from now on.
    pub fn attach(&self) -> ThreadBusPort {
        let (sender, receiver) = mpsc::channel();
        let mut ports = self.ports.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let id = ports.len();
        ports.push((id, sender));
        ThreadBusPort { bus: self.clone(), id, inbox: Mutex::new(receiver) }
    }
}

impl FrameTransport for ThreadBusPort {
    fn name(&self) -> &str {
        &self.bus.name
    }

    fn send(&self, frame: &Frame) -> Result<(), TransportError> {
        let ports = self.bus.ports.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        for (id, sender) in ports.iter() {
            if *id != self.id {
                // A port whose owner has gone is like a node switched off: the frame is lost.
                let _ = sender.send(*frame);
            }
        }
        Ok(())
    }

    fn receive(&self, timeout: Duration) -> Result<Option<Received>, TransportError> {
        let inbox = self.inbox.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match inbox.recv_timeout(timeout) {
            Ok(frame) => Ok(Some(Received::Data(frame))),
            Err(mpsc::RecvTimeoutError::Timeout) => Ok(None),
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                Err(TransportError::Disconnected { bus: self.bus.name.clone() })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use cmor_protocol::CanId;

    use super::*;

    #[test]
    fn every_port_but_the_sender_receives_each_frame() {
        let bus = ThreadBus::new("bench0");
        let (a, b, c) = (bus.attach(), bus.attach(), bus.attach());
        let frame = Frame::new(CanId::standard(0x181).unwrap(), &[1, 2]).unwrap();
        a.send(&frame).unwrap();
        for port in [&b, &c] {
            assert_eq!(port.receive(Duration::from_millis(100)).unwrap(), Some(Received::Data(frame)));
        }
        assert_eq!(a.receive(Duration::from_millis(10)).unwrap(), None);
    }
}
