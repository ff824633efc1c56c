//! The robot bus a scenario assumes: which fieldbus ([`Fieldbus`]), its bitrate, its transmit
//! queues, and how lockstep carries it ([`BusModel`]).

use cmor_config_file::ConfigError;
use serde::{Deserialize, Serialize};

/// The fieldbus between the controller and the robot's nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fieldbus {
    /// CANopen over CAN: the controller is the NMT master, SYNC producer and SDO client of
    /// four CiA 402 drives, four force sensors and the pose source.
    #[default]
    Canopen,
    /// EtherCAT: the controller is ethercrab's MainDevice, the robot's nodes SubDevices on
    /// one segment with CoE (the paper's robot). The bitrate, the model and the transmit queues
    /// are CAN's and do not apply.
    Ethercat,
}

impl Fieldbus {
    /// The fieldbus's name as a scenario writes it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Canopen => "canopen",
            Self::Ethercat => "ethercat",
        }
    }
}

/// How the lockstep runner carries the robot bus's frames. Real-time and process runs carry them
/// on the bus they run on (in-process, vcan, a real interface) and ignore it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BusModel {
    /// As a real CAN bus would ([`crate::ArbitratedBus`]): a frame at a time at the bitrate, by
    /// priority, late when the cycle is full, lost when a transmit queue overflows. The default:
    /// a run passes only on a bus that could carry it.
    #[default]
    Arbitrated,
    /// Every frame within its cycle, as vcan carries it, whatever the bitrate: for control
    /// studies that set the bus aside. Flagged in every report; the load figures still say what
    /// a real bus would have done.
    Instant,
}

impl BusModel {
    /// The model's name as a scenario writes it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Arbitrated => "arbitrated",
            Self::Instant => "instant",
        }
    }
}

/// The robot bus a scenario assumes.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// Which fieldbus.
    #[serde(default)]
    pub kind: Fieldbus,
    /// CANopen's bitrates run from 10 kbit/s to 1 Mbit/s.
    #[serde(default = "BusConfig::default_bitrate_bps")]
    pub bitrate_bps: u32,
    /// How lockstep carries the frames.
    #[serde(default)]
    pub model: BusModel,
    /// Frames each node's transmit queue holds under arbitration before it loses new ones
    /// (SocketCAN's default `txqueuelen` for CAN interfaces is 10).
    #[serde(default = "BusConfig::default_tx_queue_frames")]
    pub tx_queue_frames: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        Self {
            kind: Fieldbus::default(),
            bitrate_bps: Self::default_bitrate_bps(),
            model: BusModel::default(),
            tx_queue_frames: Self::default_tx_queue_frames(),
        }
    }
}

impl BusConfig {
    fn default_bitrate_bps() -> u32 {
        1_000_000
    }

    fn default_tx_queue_frames() -> u32 {
        10
    }

    /// Whether a real bus could run this: a CANopen bitrate, a transmit queue of at least one frame.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.tx_queue_frames == 0 {
            return Err(ConfigError::new("bus.tx_queue_frames", "must be ≥ 1"));
        }
        if !(10_000..=1_000_000).contains(&self.bitrate_bps) {
            return Err(ConfigError::new(
                "bus.bitrate_bps",
                format!("{} is outside 10 000 – 1 000 000 bit/s", self.bitrate_bps),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_bus_is_arbitrated_at_1_mbit() {
        let config: BusConfig = toml::from_str("bitrate_bps = 1000000").unwrap();
        assert_eq!(config, BusConfig::default());
        assert_eq!(config.model, BusModel::Arbitrated);
    }

    #[test]
    fn the_instant_model_is_asked_for_by_name() {
        let config: BusConfig = toml::from_str("bitrate_bps = 500000\nmodel = \"instant\"").unwrap();
        assert_eq!(config.model, BusModel::Instant);
        let error = toml::from_str::<BusConfig>("bitrate_bps = 500000\nmodel = \"ideal\"").unwrap_err();
        assert!(error.to_string().contains("arbitrated") && error.to_string().contains("instant"), "{error}");
    }

    #[test]
    fn the_old_arbitration_switch_is_refused_by_name() {
        let error = toml::from_str::<BusConfig>("bitrate_bps = 500000\narbitration = true").unwrap_err();
        assert!(error.to_string().contains("arbitration"), "{error}");
    }
}
