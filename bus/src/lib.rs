//! Transports that carry [`Frame`]s between the cores. A CAN bus is a broadcast medium: every
//! node but the sender sees every frame, in the order the bus carried them. [`MemoryBus`] is
//! that medium in memory, for the single-threaded lockstep runner; [`SocketCanPort`] is a
//! real bus (vcan0, can0) through the kernel's SocketCAN.

pub mod bit_timing;
mod memory;
mod socketcan;

pub use memory::{EndpointId, MemoryBus, TimestampedFrame};
pub use socketcan::{Received, SocketCanError, SocketCanPort};
