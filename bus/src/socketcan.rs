//! SocketCAN transport: a raw CAN socket on one interface (`vcan0`, `can0`), carrying this
//! project's [`Frame`]s as classic CAN 2.0 frames, with kernel filters and error frames.
//!
//! On a kernel without CAN support (`CONFIG_CAN` unset, as on this project's build machines)
//! opening fails with [`SocketCanError::NoCanInKernel`], which says so and names the
//! alternatives, instead of the bare "os error 97" (EAFNOSUPPORT) the socket call returns.

use std::io;
use std::time::{Duration, SystemTime};

use cmor_protocol::{CanId, Frame};
use socketcan::{CanFilter, CanFrame, CanSocket, EmbeddedFrame, ExtendedId, Id, Socket, SocketOptions, StandardId};

const VM_HINT: &str = "run on the in-memory bus (the default of `harness run`), or inside the vcan VM: \
                       `vcan-setup/vcan-vm.sh <command>`";

/// Why a SocketCAN operation failed, with the interface.
#[derive(Debug, thiserror::Error)]
pub enum SocketCanError {
    #[error(
        "{interface}: this kernel has no CAN support (CONFIG_CAN is not set: no CAN socket can be created); {VM_HINT}"
    )]
    /// The kernel has no CAN sockets at all.
    NoCanInKernel {
        /// The interface asked for.
        interface: String,
    },
    #[error(
        "{interface}: no such network interface; create vcan0 and vcan1 with `sudo vcan-setup/create-vcan.sh`, or {VM_HINT}"
    )]
    /// The interface does not exist.
    NoSuchInterface {
        /// The interface asked for.
        interface: String,
    },
    #[error("{interface}: {operation}: {source}")]
    /// An operation on the socket failed.
    Io {
        /// The socket's interface.
        interface: String,
        /// What was being done (`send`, `bind` …).
        operation: &'static str,
        /// The operating system's error.
        source: io::Error,
    },
}

/// What a read returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Received {
    /// A data frame.
    Data(Frame),
    /// A remote frame: this project's protocol has none; reported so that callers can count it.
    Remote {
        /// Its identifier.
        id: CanId,
    },
    /// An error frame (only after [`SocketCanPort::accept_error_frames`]): the error class
    /// bits of `linux/can/error.h`.
    Error {
        /// The class bits.
        class: u32,
    },
}

/// One raw CAN socket bound to one interface.
#[derive(Debug)]
pub struct SocketCanPort {
    interface: String,
    socket: CanSocket,
}

fn to_socketcan(frame: &Frame) -> Option<CanFrame> {
    let id = match frame.id() {
        CanId::Standard(raw) => Id::Standard(StandardId::new(raw)?),
        CanId::Extended(raw) => Id::Extended(ExtendedId::new(raw)?),
    };
    CanFrame::new(id, frame.data())
}

fn from_id(id: Id) -> Option<CanId> {
    match id {
        Id::Standard(id) => CanId::standard(id.as_raw()).ok(),
        Id::Extended(id) => CanId::extended(id.as_raw()).ok(),
    }
}

impl SocketCanPort {
    /// Open a raw CAN socket on `interface`.
    pub fn open(interface: &str) -> Result<Self, SocketCanError> {
        let named = |source: io::Error| {
            let interface = interface.to_string();
            match source.raw_os_error() {
                Some(libc_errno::EAFNOSUPPORT) => SocketCanError::NoCanInKernel { interface },
                // The name is looked up before any CAN socket exists: ask the kernel whether
                // it could make one at all, to tell "no interface" from "no CAN".
                Some(libc_errno::ENODEV) => match CanSocket::open_iface(0) {
                    Err(probe) if probe.raw_os_error() == Some(libc_errno::EAFNOSUPPORT) => {
                        SocketCanError::NoCanInKernel { interface }
                    }
                    _ => SocketCanError::NoSuchInterface { interface },
                },
                _ => SocketCanError::Io { interface, operation: "open", source },
            }
        };
        let socket = CanSocket::open(interface).map_err(named)?;
        Ok(Self { interface: interface.to_string(), socket })
    }

    /// The interface's name (`vcan0`).
    pub fn interface(&self) -> &str {
        &self.interface
    }

    fn io(&self, operation: &'static str) -> impl FnOnce(io::Error) -> SocketCanError + '_ {
        move |source| SocketCanError::Io { interface: self.interface.clone(), operation, source }
    }

    /// Only frames whose identifier matches one of `(id, mask)` are received.
    pub fn set_filters(&self, filters: &[(u32, u32)]) -> Result<(), SocketCanError> {
        let filters: Vec<CanFilter> = filters.iter().map(|&(id, mask)| CanFilter::new(id, mask)).collect();
        self.socket.set_filters(&filters).map_err(self.io("set filters"))
    }

    /// Receive error frames too (bus-off, controller problems, …).
    pub fn accept_error_frames(&self) -> Result<(), SocketCanError> {
        self.socket.set_error_filter_accept_all().map_err(self.io("set error filter"))
    }

    /// Also receive the frames this socket sends (off by default, as in the kernel).
    pub fn receive_own_frames(&self, enabled: bool) -> Result<(), SocketCanError> {
        self.socket.set_recv_own_msgs(enabled).map_err(self.io("set receive own"))
    }

    /// Write one frame; an error names the interface.
    pub fn send(&self, frame: &Frame) -> Result<(), SocketCanError> {
        let frame = to_socketcan(frame).ok_or_else(|| SocketCanError::Io {
            interface: self.interface.clone(),
            operation: "send",
            source: io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("frame {} cannot be a CAN 2.0 frame", frame.id()),
            ),
        })?;
        self.socket.write_frame(&frame).map_err(self.io("send"))
    }

    /// Have the kernel stamp each received frame (`SO_TIMESTAMPNS`), for
    /// [`SocketCanPort::receive_stamped`].
    pub fn enable_receive_timestamps(&self) -> Result<(), SocketCanError> {
        self.socket.set_recv_timestamp(true).map_err(self.io("enable receive timestamps"))
    }

    /// The next frame with the time the kernel received it, or `None` when `timeout` passes
    /// first. Needs [`SocketCanPort::enable_receive_timestamps`].
    pub fn receive_stamped(&self, timeout: Duration) -> Result<Option<(Received, SystemTime)>, SocketCanError> {
        self.socket.set_read_timeout(timeout).map_err(self.io("set read timeout"))?;
        match self.socket.read_frame_with_timestamp() {
            Ok((frame, at)) => Ok(Self::received(frame).map(|received| (received, at))),
            Err(error) if matches!(error.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => Ok(None),
            Err(error) => Err(self.io("receive")(error)),
        }
    }

    fn received(frame: CanFrame) -> Option<Received> {
        match frame {
            CanFrame::Data(frame) => {
                let id = from_id(frame.id());
                id.and_then(|id| Frame::new(id, frame.data()).ok()).map(Received::Data)
            }
            CanFrame::Remote(frame) => from_id(frame.id()).map(|id| Received::Remote { id }),
            CanFrame::Error(frame) => Some(Received::Error { class: frame.error_bits() }),
        }
    }

    /// The next frame, or `None` when `timeout` passes first.
    pub fn receive(&self, timeout: Duration) -> Result<Option<Received>, SocketCanError> {
        match self.socket.read_frame_timeout(timeout) {
            Ok(frame) => Ok(Self::received(frame)),
            Err(error) if matches!(error.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => Ok(None),
            Err(error) => Err(self.io("receive")(error)),
        }
    }
}

/// The two errno values that tell the cases apart (Linux, all architectures).
mod libc_errno {
    pub const ENODEV: i32 = 19;
    pub const EAFNOSUPPORT: i32 = 97;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_convert_both_ways_for_both_id_widths() {
        for frame in [
            Frame::new(CanId::standard(0x181).unwrap(), &[1, 2, 3]).unwrap(),
            Frame::new(CanId::extended(0x1ABC_DEF0).unwrap(), &[]).unwrap(),
        ] {
            let converted = to_socketcan(&frame).unwrap();
            let back = Frame::new(from_id(converted.id()).unwrap(), converted.data()).unwrap();
            assert_eq!(back, frame);
        }
    }

    /// Where this kernel has no CAN (this project's build machines), the error says so; where
    /// it has CAN but no such interface, it says that. Either way it names the interface.
    #[test]
    fn opening_a_missing_interface_says_why_and_what_to_do() {
        let error = SocketCanPort::open("cmor-absent0").unwrap_err();
        let message = error.to_string();
        assert!(message.starts_with("cmor-absent0: "), "{message}");
        match error {
            SocketCanError::NoCanInKernel { .. } => assert!(message.contains("no CAN support"), "{message}"),
            SocketCanError::NoSuchInterface { .. } => assert!(message.contains("create-vcan.sh"), "{message}"),
            SocketCanError::Io { .. } => panic!("not told apart: {message}"),
        }
        assert!(message.contains("vcan-vm.sh"), "{message}");
    }
}
