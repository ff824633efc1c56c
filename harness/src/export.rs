//! `harness export RUN candump|pcapng|csv`: a recorded run in the formats other tools want,
//! written from its MCAP: candump logs for can-utils and cantools, a pcapng capture for
//! Wireshark (both CAN buses, and the EtherCAT link where the run had one), and the per-cycle
//! signals as CSV for a spreadsheet. A damaged or cut-short recording is exported as far as it
//! is whole, and the export says so.

use std::path::{Path, PathBuf};
use std::time::Duration;

use cmor_protocol::{CanId, Frame};
use cmor_recorder::candump::CandumpLog;
use cmor_recorder::pcapng::{Interface, LinkType, PcapngWriter, socketcan_packet};
use cmor_recorder::topics::{
    AdhesionMarginMessage, CanFrameMessage, ControllerStateMessage, CycleTimingMessage, EthercatFrameMessage,
    PoseInFrame, SlipMessage, Topic, TrackingErrorMessage, WheelsMessage,
};
use cmor_recorder::{RecordError, Recording};

use crate::recording::{ROBOT_CANDUMP_FILE, ROBOT_INTERFACE, TEST_CANDUMP_FILE, TEST_INTERFACE};

/// What to export a run as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ExportFormat {
    /// `robot.candump.log` and `test.candump.log`, as `candump -L` writes them.
    Candump,
    /// `capture.pcapng`: the CAN buses as vcan0 and vcan1 (SocketCAN), the EtherCAT link as
    /// `ethercat` (Ethernet).
    Pcapng,
    /// `signals.csv`: one row per control cycle.
    Csv,
}

/// The pcapng export's file name.
pub const PCAPNG_FILE: &str = "capture.pcapng";
/// The CSV export's file name.
pub const CSV_FILE: &str = "signals.csv";

/// An export that could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The recording could not be read.
    #[error(transparent)]
    Recording(#[from] RecordError),
    /// A recorded CAN frame is not one (more than 8 bytes, an identifier out of range).
    #[error("{path}: {topic} message {index} is not a CAN frame: {reason}")]
    BadFrame {
        /// The recording.
        path: PathBuf,
        /// Its topic.
        topic: &'static str,
        /// Which message of the topic.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// A file could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The CSV could not be written.
    #[error("writing {path}: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// Why.
        source: csv::Error,
    },
}

/// What an export wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exported {
    /// The files, with how many frames or rows each holds.
    pub files: Vec<(PathBuf, usize)>,
    /// Where the recording stops being whole, if it does: the export ends there too.
    pub incomplete: Option<String>,
}

/// Export `recording` into `out_dir` (created if needed).
pub fn export(recording: &Recording, format: ExportFormat, out_dir: &Path) -> Result<Exported, ExportError> {
    std::fs::create_dir_all(out_dir).map_err(|source| ExportError::Write { path: out_dir.to_path_buf(), source })?;
    let files = match format {
        ExportFormat::Candump => {
            let mut files = Vec::new();
            for (topic, file, interface) in [
                (Topic::RobotBus, ROBOT_CANDUMP_FILE, ROBOT_INTERFACE),
                (Topic::TestBus, TEST_CANDUMP_FILE, TEST_INTERFACE),
            ] {
                let frames = can_frames(recording, topic)?;
                if frames.is_empty() {
                    continue;
                }
                let path = out_dir.join(file);
                let mut log = CandumpLog::create(&path, interface)?;
                for (at, frame) in &frames {
                    log.write(*at, frame)?;
                }
                log.flush()?;
                files.push((path, frames.len()));
            }
            files
        }
        ExportFormat::Pcapng => vec![write_pcapng(recording, &out_dir.join(PCAPNG_FILE))?],
        ExportFormat::Csv => vec![write_csv(recording, &out_dir.join(CSV_FILE))?],
    };
    let incomplete = match (&recording.truncated, recording.damage.first()) {
        (_, Some(damage)) => Some(format!("damaged {damage}")),
        (Some(cut), None) => Some(cut.clone()),
        (None, None) => None,
    };
    Ok(Exported { files, incomplete })
}

/// A bus's frames, in order, with their times.
fn can_frames(recording: &Recording, topic: Topic) -> Result<Vec<(Duration, Frame)>, ExportError> {
    let bad = |index: usize, reason: String| ExportError::BadFrame {
        path: recording.path.clone(),
        topic: topic.name(),
        index,
        reason,
    };
    let mut frames = Vec::new();
    for (index, (at, message)) in recording.decode::<CanFrameMessage>(topic)?.into_iter().enumerate() {
        let id = if message.is_extended {
            CanId::extended(message.id).map_err(|error| bad(index, error.to_string()))?
        } else {
            let id =
                u16::try_from(message.id).map_err(|_| bad(index, format!("id 0x{:X} is not 11 bits", message.id)))?;
            CanId::standard(id).map_err(|error| bad(index, error.to_string()))?
        };
        let frame = Frame::new(id, &message.data).map_err(|error| bad(index, error.to_string()))?;
        frames.push((at, frame));
    }
    Ok(frames)
}

fn write_pcapng(recording: &Recording, path: &Path) -> Result<(PathBuf, usize), ExportError> {
    let io = |source| ExportError::Write { path: path.to_path_buf(), source };
    let mut packets: Vec<(Duration, u32, Vec<u8>)> = Vec::new();
    for (interface, topic) in [(0, Topic::RobotBus), (1, Topic::TestBus)] {
        for (at, frame) in can_frames(recording, topic)? {
            packets.push((at, interface, socketcan_packet(&frame).to_vec()));
        }
    }
    for (at, message) in recording.decode::<EthercatFrameMessage>(Topic::EthercatFrames)? {
        packets.push((at, 2, message.data));
    }
    // In time order across the links; a bus's own order kept among equal times.
    packets.sort_by_key(|(at, interface, _)| (*at, *interface));
    let interfaces = [
        Interface { link_type: LinkType::CanSocketcan, name: ROBOT_INTERFACE },
        Interface { link_type: LinkType::CanSocketcan, name: TEST_INTERFACE },
        Interface { link_type: LinkType::Ethernet, name: "ethercat" },
    ];
    let file = std::fs::File::create(path).map_err(io)?;
    let mut writer = PcapngWriter::with_interfaces(std::io::BufWriter::new(file), &interfaces).map_err(io)?;
    for (at, interface, bytes) in &packets {
        writer.frame_on(*interface, at.as_micros() as u64, bytes).map_err(io)?;
    }
    writer.finish().map_err(io)?;
    Ok((path.to_path_buf(), packets.len()))
}

/// One control cycle's signals, as `signals.csv` has them (its header: these names).
#[derive(Debug, serde::Serialize)]
struct SignalRow {
    time_s: f64,
    reference_x_m: Option<f64>,
    reference_y_m: Option<f64>,
    reference_heading_rad: Option<f64>,
    estimate_x_m: Option<f64>,
    estimate_y_m: Option<f64>,
    estimate_heading_rad: Option<f64>,
    true_x_m: Option<f64>,
    true_y_m: Option<f64>,
    true_heading_rad: Option<f64>,
    law_x_e_m: Option<f64>,
    law_y_e_m: Option<f64>,
    law_theta_e_rad: Option<f64>,
    true_position_error_m: Option<f64>,
    true_heading_error_rad: Option<f64>,
    p_hat: Option<f64>,
    p_true: Option<f64>,
    commanded_right_rad_s: Option<f64>,
    commanded_left_rad_s: Option<f64>,
    actual_front_left_rad_s: Option<f64>,
    actual_front_right_rad_s: Option<f64>,
    actual_rear_right_rad_s: Option<f64>,
    actual_rear_left_rad_s: Option<f64>,
    holding_margin: Option<f64>,
    phase: Option<String>,
    supervisor: Option<String>,
    stop_reason: Option<String>,
    compute_us: f64,
    robot_frames: u32,
    test_frames: u32,
}

/// The messages of one topic, read in time order: the latest at or before a time.
struct Held<T> {
    messages: Vec<(Duration, T)>,
    next: usize,
}

impl<T> Held<T> {
    fn new(messages: Vec<(Duration, T)>) -> Self {
        Self { messages, next: 0 }
    }

    /// The latest message at or before `at`; `at` must not go back.
    fn at(&mut self, at: Duration) -> Option<&T> {
        while self.messages.get(self.next).is_some_and(|(time, _)| *time <= at) {
            self.next += 1;
        }
        self.next.checked_sub(1).map(|i| &self.messages[i].1)
    }
}

fn write_csv(recording: &Recording, path: &Path) -> Result<(PathBuf, usize), ExportError> {
    let csv_error = |source| ExportError::Csv { path: path.to_path_buf(), source };
    let mut reference = Held::new(recording.decode::<PoseInFrame>(Topic::ReferencePose)?);
    let mut estimate = Held::new(recording.decode::<PoseInFrame>(Topic::EstimatedPose)?);
    let mut truth = Held::new(recording.decode::<PoseInFrame>(Topic::TruePose)?);
    let mut errors = Held::new(recording.decode::<TrackingErrorMessage>(Topic::TrackingError)?);
    let mut slip = Held::new(recording.decode::<SlipMessage>(Topic::Slip)?);
    let mut wheels = Held::new(recording.decode::<WheelsMessage>(Topic::Wheels)?);
    let mut margin = Held::new(recording.decode::<AdhesionMarginMessage>(Topic::AdhesionMargin)?);
    let mut state = Held::new(recording.decode::<ControllerStateMessage>(Topic::ControllerState)?);
    let mut writer = csv::Writer::from_path(path).map_err(csv_error)?;
    let cycles = recording.decode::<CycleTimingMessage>(Topic::Timing)?;
    for (at, timing) in &cycles {
        let pose = |pose: Option<&PoseInFrame>| {
            pose.map_or((None, None, None), |p| {
                (Some(p.pose.position.x), Some(p.pose.position.y), Some(p.heading_rad()))
            })
        };
        let (reference_x_m, reference_y_m, reference_heading_rad) = pose(reference.at(*at));
        let (estimate_x_m, estimate_y_m, estimate_heading_rad) = pose(estimate.at(*at));
        let (true_x_m, true_y_m, true_heading_rad) = pose(truth.at(*at));
        let error = errors.at(*at);
        let slip = slip.at(*at);
        let wheels = wheels.at(*at);
        let state = state.at(*at);
        let actual = |i: usize| wheels.map(|w| w.actual_rad_s[i]);
        writer
            .serialize(SignalRow {
                time_s: at.as_secs_f64(),
                reference_x_m,
                reference_y_m,
                reference_heading_rad,
                estimate_x_m,
                estimate_y_m,
                estimate_heading_rad,
                true_x_m,
                true_y_m,
                true_heading_rad,
                law_x_e_m: error.map(|e| e.law_x_e_m),
                law_y_e_m: error.map(|e| e.law_y_e_m),
                law_theta_e_rad: error.map(|e| e.law_theta_e_rad),
                true_position_error_m: error.map(|e| e.true_position_error_m),
                true_heading_error_rad: error.map(|e| e.true_heading_error_rad),
                p_hat: slip.map(|s| s.p_hat),
                p_true: slip.map(|s| s.p_true),
                commanded_right_rad_s: wheels.map(|w| w.commanded_right_rad_s),
                commanded_left_rad_s: wheels.map(|w| w.commanded_left_rad_s),
                actual_front_left_rad_s: actual(0),
                actual_front_right_rad_s: actual(1),
                actual_rear_right_rad_s: actual(2),
                actual_rear_left_rad_s: actual(3),
                holding_margin: margin.at(*at).map(|m| m.holding_margin),
                phase: state.map(|s| s.phase.to_string()),
                supervisor: state.map(|s| s.supervisor.to_string()),
                stop_reason: state.and_then(|s| s.stop_reason.clone()),
                compute_us: timing.compute_us,
                robot_frames: timing.robot_frames,
                test_frames: timing.test_frames,
            })
            .map_err(csv_error)?;
    }
    writer.flush().map_err(|source| ExportError::Write { path: path.to_path_buf(), source })?;
    Ok((path.to_path_buf(), cycles.len()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_held_topic_gives_the_latest_message_at_or_before_the_time() {
        let ms = Duration::from_millis;
        let mut held = Held::new(vec![(ms(10), 'a'), (ms(20), 'b'), (ms(20), 'c'), (ms(40), 'd')]);
        assert_eq!(held.at(ms(5)), None);
        assert_eq!(held.at(ms(10)), Some(&'a'));
        assert_eq!(held.at(ms(25)), Some(&'c'));
        assert_eq!(held.at(ms(39)), Some(&'c'));
        assert_eq!(held.at(ms(100)), Some(&'d'));
    }
}
