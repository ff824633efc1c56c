//! Every medium frames cross between the CMo-R's nodes, and the layers around them.
//!
//! For the lockstep runner, on a virtual clock behind one small interface ([`Medium`]: send,
//! deliver until a time, end of cycle): the instant broadcast bus ([`InstantBus`], as vcan
//! carries frames), the arbitrated CAN bus ([`ArbitratedBus`], a frame at a time by priority at
//! a bitrate), the fault layer ([`Faulted`], the timeline's bus events) and the load accounting
//! ([`Accounted`], what the traffic would cost a real bus), put together as the robot bus
//! ([`CanBus`]). For the real-time runners, on the wall clock: a SocketCAN port
//! ([`SocketCanPort`]) and a bus between threads ([`ThreadBus`]), both a [`FrameTransport`].
//!
//! It knows frames, not what they mean: the CANopen codecs are `cmor-protocol`'s, and no
//! runner, scenario or core lives here.

#![warn(missing_docs)]

mod arbitrated;
pub mod bit_timing;
mod bus_config;
mod bus_kind;
mod can_bus;
mod faults;
mod frame_source;
mod instant;
mod load;
mod medium;
mod socketcan;
pub mod socketcand;
mod tapped_frame;
mod thread_bus;
mod transport;

pub use arbitrated::{ArbitratedBus, ArbitrationMetrics};
pub use bus_config::{BusConfig, BusModel, Fieldbus};
pub use bus_kind::BusKind;
pub use can_bus::{CanBus, CanMedium};
pub use faults::{BusFault, BusFaultCounts, BusFaultKind, BusFaults, Faulted};
pub use frame_source::FrameSource;
pub use instant::InstantBus;
pub use load::{Accounted, BusLoad, BusLoadMetrics};
pub use medium::{Carried, Medium};
pub use socketcan::{Received, SocketCanError, SocketCanPort};
pub use tapped_frame::TappedFrame;
pub use thread_bus::{ThreadBus, ThreadBusPort};
pub use transport::{FrameTransport, TransportError};
