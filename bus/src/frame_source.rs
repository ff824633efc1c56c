//! Who put a frame on a bus.

/// Which side put a frame on a bus: the node a medium keeps it from (a CAN node does not hear
/// its own frames) and the name a recording gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, strum::IntoStaticStr, strum::EnumString, strum::VariantArray)]
#[strum(serialize_all = "snake_case")]
pub enum FrameSource {
    /// The controller core or program.
    Controller,
    /// The emulated hardware: drives, sensors, pose source.
    Emulator,
    /// A frame from outside both cores: a fault's, or a test's `cansend`.
    Injected,
}

impl FrameSource {
    /// The name a recording stores.
    pub fn name(self) -> &'static str {
        self.into()
    }
}

#[cfg(test)]
mod tests {
    use strum::VariantArray as _;

    use super::*;

    #[test]
    fn every_source_reads_back_from_its_name() {
        for source in FrameSource::VARIANTS {
            assert_eq!(source.name().parse::<FrameSource>(), Ok(*source));
        }
        assert_eq!(FrameSource::Injected.name(), "injected");
        assert!("gateway".parse::<FrameSource>().is_err());
    }
}
