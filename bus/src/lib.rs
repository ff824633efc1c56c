//! Transports that carry [`Frame`]s between the cores. A CAN bus is a broadcast medium: every
//! node but the sender sees every frame, in the order the bus carried them. [`MemoryBus`] is
//! that medium in memory, for the single-threaded lockstep runner; SocketCAN and the
//! user-space hub join it later behind the same frame type.

mod memory;

pub use memory::{EndpointId, MemoryBus, TimestampedFrame};
