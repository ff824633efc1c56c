//! `harness export RUN candump|pcapng|csv`: a recorded run in the formats other tools want,
//! written from its MCAP: candump logs for can-utils and cantools, a pcapng capture for
//! Wireshark (both CAN buses, and the EtherCAT link where the run had one), and the per-cycle
//! signals as CSV for a spreadsheet. A damaged or cut-short recording is exported as far as it
//! is whole, and the export says so.

use std::path::{Path, PathBuf};
use std::time::Duration;

use cmor_protocol::{CanId, Frame};
use cmor_recorder::candump::CandumpLog;
use cmor_recorder::messages::{
    AdhesionMargin, CanFrame, ControllerState, CycleTiming, EthercatFrame, PoseInFrame, Slip, TrackingError, Wheels,
    planar,
};
use cmor_recorder::pcapng::{Interface, LinkType, PcapngWriter, socketcan_packet};
use cmor_recorder::topics::Topic;
use cmor_recorder::{RecordError, stream_recording};
use prost::Message as _;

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

/// Export the recording at `mcap` into `out_dir` (created if needed), reading it once, front
/// to back, with memory bounded whatever its length.
pub fn export(mcap: &Path, format: ExportFormat, out_dir: &Path) -> Result<Exported, ExportError> {
    std::fs::create_dir_all(out_dir).map_err(|source| ExportError::Write { path: out_dir.to_path_buf(), source })?;
    let mut sink: Box<dyn Sink> = match format {
        ExportFormat::Candump => Box::new(CandumpSink::new(out_dir)),
        ExportFormat::Pcapng => Box::new(PcapngSink::create(&out_dir.join(PCAPNG_FILE))?),
        ExportFormat::Csv => Box::new(CsvSink::create(&out_dir.join(CSV_FILE))?),
    };
    let mut first_error = None;
    let mut index = [0usize; Topic::ALL.len()];
    let info = stream_recording(mcap, |name, at, body| {
        let Some(topic) = Topic::ALL.into_iter().find(|t| t.name() == name) else { return };
        if first_error.is_none() {
            let result = sink.message(topic, at, body).map_err(|error| error.at(mcap, topic, index[topic.index()]));
            first_error = result.err();
        }
        index[topic.index()] += 1;
    })?;
    if let Some(error) = first_error {
        return Err(error);
    }
    let files = sink.finish()?;
    let incomplete = match (&info.truncated, info.damage.first()) {
        (_, Some(damage)) => Some(format!("damaged {damage}")),
        (Some(cut), None) => Some(cut.clone()),
        (None, None) => None,
    };
    Ok(Exported { files, incomplete })
}

/// Why one message could not be exported, before it is placed in the file.
#[derive(Debug)]
enum MessageError {
    Decode(prost::DecodeError),
    NotAFrame(String),
    Export(ExportError),
}

impl MessageError {
    fn at(self, path: &Path, topic: Topic, index: usize) -> ExportError {
        match self {
            Self::Decode(source) => ExportError::Recording(RecordError::Message {
                path: path.to_path_buf(),
                topic: topic.name().to_string(),
                index,
                source,
            }),
            Self::NotAFrame(reason) => {
                ExportError::BadFrame { path: path.to_path_buf(), topic: topic.name(), index, reason }
            }
            Self::Export(error) => error,
        }
    }
}

impl From<prost::DecodeError> for MessageError {
    fn from(error: prost::DecodeError) -> Self {
        Self::Decode(error)
    }
}

impl From<ExportError> for MessageError {
    fn from(error: ExportError) -> Self {
        Self::Export(error)
    }
}

impl From<RecordError> for MessageError {
    fn from(error: RecordError) -> Self {
        Self::Export(ExportError::Recording(error))
    }
}

/// Where an export's messages go, one at a time in file order.
trait Sink {
    fn message(&mut self, topic: Topic, at: Duration, body: &[u8]) -> Result<(), MessageError>;
    /// Close the files: each with how many frames or rows it holds.
    fn finish(self: Box<Self>) -> Result<Vec<(PathBuf, usize)>, ExportError>;
}

/// A recorded CAN frame as a frame.
fn can_frame(body: &[u8]) -> Result<Frame, MessageError> {
    let message = CanFrame::decode(body)?;
    let bad = |reason: String| MessageError::NotAFrame(reason);
    let id = if message.is_extended {
        CanId::extended(message.id).map_err(|error| bad(error.to_string()))?
    } else {
        let id = u16::try_from(message.id).map_err(|_| bad(format!("id 0x{:X} is not 11 bits", message.id)))?;
        CanId::standard(id).map_err(|error| bad(error.to_string()))?
    };
    Frame::new(id, &message.data).map_err(|error| bad(error.to_string()))
}

/// The two candump logs, each created with its bus's first frame.
struct CandumpSink {
    logs: [(PathBuf, &'static str, Option<CandumpLog>, usize); 2],
}

impl CandumpSink {
    fn new(out_dir: &Path) -> Self {
        Self {
            logs: [
                (out_dir.join(ROBOT_CANDUMP_FILE), ROBOT_INTERFACE, None, 0),
                (out_dir.join(TEST_CANDUMP_FILE), TEST_INTERFACE, None, 0),
            ],
        }
    }
}

impl Sink for CandumpSink {
    fn message(&mut self, topic: Topic, at: Duration, body: &[u8]) -> Result<(), MessageError> {
        let bus = match topic {
            Topic::RobotBus => 0,
            Topic::TestBus => 1,
            _ => return Ok(()),
        };
        let frame = can_frame(body)?;
        let (path, interface, log, count) = &mut self.logs[bus];
        let log = match log {
            Some(log) => log,
            None => log.insert(CandumpLog::create(path, interface)?),
        };
        log.write(at, &frame)?;
        *count += 1;
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<Vec<(PathBuf, usize)>, ExportError> {
        let mut files = Vec::new();
        for (path, _, log, count) in self.logs {
            if let Some(mut log) = log {
                log.flush()?;
                files.push((path, count));
            }
        }
        Ok(files)
    }
}

/// How far (run time) a packet may come later in the file than one after it in time: the
/// recorder writes each bus in time order, the two buses a batch at a time (64 cycles).
const REORDER_WINDOW_US: u64 = 1_000_000;

/// A packet waiting in the reorder buffer: (time µs, file order, interface, bytes), ordered
/// by time and then by file order.
type Pending = (u64, usize, u32, Vec<u8>);

/// The capture: both CAN buses and the EtherCAT link, in time order across them through a
/// reorder buffer of [`REORDER_WINDOW_US`] (bounded: a second of frames).
struct PcapngSink {
    path: PathBuf,
    writer: PcapngWriter<std::io::BufWriter<std::fs::File>>,
    packets: usize,
    pending: std::collections::BinaryHeap<std::cmp::Reverse<Pending>>,
    latest_us: u64,
}

impl PcapngSink {
    fn create(path: &Path) -> Result<Self, ExportError> {
        let io = |source| ExportError::Write { path: path.to_path_buf(), source };
        let interfaces = [
            Interface { link_type: LinkType::CanSocketcan, name: ROBOT_INTERFACE },
            Interface { link_type: LinkType::CanSocketcan, name: TEST_INTERFACE },
            Interface { link_type: LinkType::Ethernet, name: "ethercat" },
        ];
        let file = std::fs::File::create(path).map_err(io)?;
        let writer = PcapngWriter::with_interfaces(std::io::BufWriter::new(file), &interfaces).map_err(io)?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            packets: 0,
            pending: std::collections::BinaryHeap::new(),
            latest_us: 0,
        })
    }

    /// Write out every packet up to `until_us`: what no packet still to come can precede.
    fn write_older_than(&mut self, until_us: u64) -> Result<(), ExportError> {
        while let Some(std::cmp::Reverse((time_us, _, _, _))) = self.pending.peek()
            && *time_us <= until_us
        {
            let Some(std::cmp::Reverse((time_us, _, interface, packet))) = self.pending.pop() else { break };
            self.writer
                .frame_on(interface, time_us, &packet)
                .map_err(|source| ExportError::Write { path: self.path.clone(), source })?;
        }
        Ok(())
    }
}

impl Sink for PcapngSink {
    fn message(&mut self, topic: Topic, at: Duration, body: &[u8]) -> Result<(), MessageError> {
        let time_us = u64::try_from(at.as_micros()).unwrap_or(u64::MAX);
        let (interface, packet) = match topic {
            Topic::RobotBus | Topic::TestBus => {
                (u32::from(topic == Topic::TestBus), socketcan_packet(&can_frame(body)?).to_vec())
            }
            Topic::EthercatFrames => (2, EthercatFrame::decode(body)?.data),
            _ => return Ok(()),
        };
        self.pending.push(std::cmp::Reverse((time_us, self.packets, interface, packet)));
        self.packets += 1;
        self.latest_us = self.latest_us.max(time_us);
        self.write_older_than(self.latest_us.saturating_sub(REORDER_WINDOW_US))?;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<Vec<(PathBuf, usize)>, ExportError> {
        self.write_older_than(u64::MAX)?;
        self.writer.finish().map_err(|source| ExportError::Write { path: self.path.clone(), source })?;
        Ok(vec![(self.path, self.packets)])
    }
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
    p_hat_right: Option<f64>,
    p_hat_left: Option<f64>,
    true_slip_ratio_right: Option<f64>,
    true_slip_ratio_left: Option<f64>,
    lateral_hat_m_s: Option<f64>,
    true_lateral_m_s: Option<f64>,
    gyro_bias_hat_rad_s: Option<f64>,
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

/// The CSV: the latest message of each per-cycle topic, written out as a row at each cycle's
/// timing message (the recorder writes it last in its cycle).
struct CsvSink {
    path: PathBuf,
    writer: csv::Writer<std::fs::File>,
    rows: usize,
    reference: Option<PoseInFrame>,
    estimate: Option<PoseInFrame>,
    truth: Option<PoseInFrame>,
    errors: Option<TrackingError>,
    slip: Option<Slip>,
    wheels: Option<Wheels>,
    margin: Option<AdhesionMargin>,
    state: Option<ControllerState>,
}

impl CsvSink {
    fn create(path: &Path) -> Result<Self, ExportError> {
        let writer =
            csv::Writer::from_path(path).map_err(|source| ExportError::Csv { path: path.to_path_buf(), source })?;
        Ok(Self {
            path: path.to_path_buf(),
            writer,
            rows: 0,
            reference: None,
            estimate: None,
            truth: None,
            errors: None,
            slip: None,
            wheels: None,
            margin: None,
            state: None,
        })
    }

    fn row(&self, at: Duration, timing: &CycleTiming) -> SignalRow {
        let pose = |pose: &Option<PoseInFrame>| {
            pose.as_ref().map_or((None, None, None), |p| {
                let (x_m, y_m, heading_rad) = planar(p);
                (Some(x_m), Some(y_m), Some(heading_rad))
            })
        };
        let (reference_x_m, reference_y_m, reference_heading_rad) = pose(&self.reference);
        let (estimate_x_m, estimate_y_m, estimate_heading_rad) = pose(&self.estimate);
        let (true_x_m, true_y_m, true_heading_rad) = pose(&self.truth);
        let error = self.errors.as_ref();
        let wheels = self.wheels.as_ref();
        let state = self.state.as_ref();
        let actual = |i: usize| wheels.and_then(|w| w.actual_rad_s.get(i).copied());
        // The recording's NaN for "not estimated (yet)" or "not measured" is an empty cell.
        let slip = |field: fn(&Slip) -> f64| self.slip.as_ref().map(field).filter(|v| !v.is_nan());
        SignalRow {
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
            p_hat: self.slip.as_ref().map(|s| s.p_hat),
            p_true: self.slip.as_ref().map(|s| s.p_true),
            p_hat_right: slip(|s| s.p_hat_right),
            p_hat_left: slip(|s| s.p_hat_left),
            true_slip_ratio_right: slip(|s| s.true_slip_ratio_right),
            true_slip_ratio_left: slip(|s| s.true_slip_ratio_left),
            lateral_hat_m_s: slip(|s| s.lateral_hat_m_s),
            true_lateral_m_s: slip(|s| s.true_lateral_m_s),
            gyro_bias_hat_rad_s: slip(|s| s.gyro_bias_hat_rad_s),
            commanded_right_rad_s: wheels.map(|w| w.commanded_right_rad_s),
            commanded_left_rad_s: wheels.map(|w| w.commanded_left_rad_s),
            actual_front_left_rad_s: actual(0),
            actual_front_right_rad_s: actual(1),
            actual_rear_right_rad_s: actual(2),
            actual_rear_left_rad_s: actual(3),
            holding_margin: self.margin.as_ref().map(|m| m.holding_margin),
            phase: state.map(|s| s.phase().label().to_string()),
            supervisor: state.map(|s| s.supervisor().label().to_string()),
            stop_reason: state.and_then(|s| s.stop_reason.clone()),
            compute_us: timing.compute_us,
            robot_frames: timing.robot_frames,
            test_frames: timing.test_frames,
        }
    }
}

impl Sink for CsvSink {
    fn message(&mut self, topic: Topic, at: Duration, body: &[u8]) -> Result<(), MessageError> {
        match topic {
            Topic::ReferencePose => self.reference = Some(PoseInFrame::decode(body)?),
            Topic::EstimatedPose => self.estimate = Some(PoseInFrame::decode(body)?),
            Topic::TruePose => self.truth = Some(PoseInFrame::decode(body)?),
            Topic::TrackingError => self.errors = Some(TrackingError::decode(body)?),
            Topic::Slip => self.slip = Some(Slip::decode(body)?),
            Topic::Wheels => self.wheels = Some(Wheels::decode(body)?),
            Topic::AdhesionMargin => self.margin = Some(AdhesionMargin::decode(body)?),
            Topic::ControllerState => self.state = Some(ControllerState::decode(body)?),
            Topic::Timing => {
                let timing = CycleTiming::decode(body)?;
                let row = self.row(at, &timing);
                self.writer.serialize(row).map_err(|source| ExportError::Csv { path: self.path.clone(), source })?;
                self.rows += 1;
            }
            _ => {}
        }
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<Vec<(PathBuf, usize)>, ExportError> {
        self.writer.flush().map_err(|source| ExportError::Write { path: self.path.clone(), source })?;
        Ok(vec![(self.path, self.rows)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorded_frame_that_is_not_a_can_frame_is_named_as_such() {
        let nine = CanFrame { id: 1, dlc: 9, data: vec![1, 2, 3, 4, 5, 6, 7, 8, 9], ..CanFrame::default() };
        let error = can_frame(&nine.encode_to_vec()).unwrap_err().at(Path::new("r.mcap"), Topic::RobotBus, 7);
        let text = error.to_string();
        assert!(text.contains("r.mcap") && text.contains("/can/robot message 7"), "{text}");
        let wide = CanFrame { id: 4096, ..CanFrame::default() };
        let text = can_frame(&wide.encode_to_vec()).unwrap_err().at(Path::new("r.mcap"), Topic::TestBus, 0).to_string();
        assert!(text.contains("11 bits"), "{text}");
    }

    #[test]
    fn a_recorded_frame_that_is_not_protobuf_is_a_decode_error_naming_the_message() {
        let text = can_frame(&[0x12, 0xFF]).unwrap_err().at(Path::new("r.mcap"), Topic::RobotBus, 3).to_string();
        assert!(text.starts_with("r.mcap: topic /can/robot: message 3:"), "{text}");
    }
}
