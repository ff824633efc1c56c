//! The two buses of a bench.

/// Which bus a frame belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BusKind {
    /// Controller ↔ drives and sensors.
    Robot,
    /// Harness ↔ emulator: ground truth, plant commands.
    Test,
}
