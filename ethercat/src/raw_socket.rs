//! Raw Ethernet on one interface for EtherType 0x88A4, through `pnet_datalink` (an
//! `AF_PACKET` socket on Linux, as SOEM and ethercrab open theirs). The socket also sees what
//! this side sends; a frame whose source address is already marked locally administered has
//! passed an ESC and is skipped, so the segment answers only what a MainDevice sent.

use std::io;
use std::time::Duration;

use pnet_datalink::{Channel, Config, DataLinkReceiver, DataLinkSender};

use crate::frame::ETHERTYPE;

/// Why the interface could not be used, with its name.
#[derive(Debug, thiserror::Error)]
pub enum RawSocketError {
    /// No such interface.
    #[error("{iface}: no such network interface (have: {known})")]
    NoSuchInterface {
        /// The name asked for.
        iface: String,
        /// The interfaces there are.
        known: String,
    },
    /// Opening, receiving or sending failed.
    #[error("{iface}: {what}: {source}{hint}")]
    Io {
        /// The interface.
        iface: String,
        /// What was being done.
        what: &'static str,
        /// The OS error.
        source: io::Error,
        /// What to do about it.
        hint: &'static str,
    },
}

/// Raw Ethernet on one interface.
pub struct RawSocket {
    iface: String,
    tx: Box<dyn DataLinkSender>,
    rx: Box<dyn DataLinkReceiver>,
}

impl std::fmt::Debug for RawSocket {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RawSocket").field("iface", &self.iface).finish()
    }
}

impl RawSocket {
    /// Opens `iface`; a receive waits at most `read_timeout`. Needs CAP_NET_RAW.
    pub fn open(iface: &str, read_timeout: Duration) -> Result<Self, RawSocketError> {
        let interfaces = pnet_datalink::interfaces();
        let Some(interface) = interfaces.iter().find(|i| i.name == iface) else {
            let known = interfaces.iter().map(|i| i.name.as_str()).collect::<Vec<_>>().join(", ");
            return Err(RawSocketError::NoSuchInterface { iface: iface.into(), known });
        };
        let config = Config { read_timeout: Some(read_timeout), ..Config::default() };
        let io_error = |source| RawSocketError::Io {
            iface: iface.into(),
            what: "opening a raw socket",
            source,
            hint: " (raw Ethernet needs root or CAP_NET_RAW)",
        };
        match pnet_datalink::channel(interface, config).map_err(io_error)? {
            Channel::Ethernet(tx, rx) => Ok(Self { iface: iface.into(), tx, rx }),
            _ => Err(io_error(io::Error::other("not an Ethernet channel"))),
        }
    }

    /// The interface.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// The next EtherCAT frame a MainDevice sent, copied into `buffer`: its length, or `None`
    /// when the read timed out or what came was something else.
    pub fn receive(&mut self, buffer: &mut [u8]) -> Result<Option<usize>, RawSocketError> {
        match self.rx.next() {
            Ok(frame) => {
                let ethercat = frame.len() >= 14 && u16::from_be_bytes([frame[12], frame[13]]) == ETHERTYPE;
                let from_a_main_device = frame.len() >= 7 && frame[6] & 0x02 == 0;
                if !ethercat || !from_a_main_device || frame.len() > buffer.len() {
                    return Ok(None);
                }
                buffer[..frame.len()].copy_from_slice(frame);
                Ok(Some(frame.len()))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
                ) =>
            {
                Ok(None)
            }
            Err(source) => Err(RawSocketError::Io { iface: self.iface.clone(), what: "receiving", source, hint: "" }),
        }
    }

    /// Sends a whole Ethernet frame.
    pub fn send(&mut self, frame: &[u8]) -> Result<(), RawSocketError> {
        match self.tx.send_to(frame, None) {
            Some(Ok(())) => Ok(()),
            Some(Err(source)) => {
                Err(RawSocketError::Io { iface: self.iface.clone(), what: "sending", source, hint: "" })
            }
            None => Err(RawSocketError::Io {
                iface: self.iface.clone(),
                what: "sending",
                source: io::Error::other("the channel took no frame"),
                hint: "",
            }),
        }
    }
}
