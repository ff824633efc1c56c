//! Open-loop replay: a recorded robot bus fed into a fresh controller core, its outputs
//! compared frame by frame with the ones the recorded controller sent.
//!
//! A lockstep run is deterministic, so the replay of an unchanged controller is identical; a
//! change to the controller (or `--law`) shows as the first frame where the outputs part.

use std::collections::VecDeque;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Duration;

use cmor_controller::{Controller, LawKind};
use cmor_protocol::{CanId, Frame};
use cmor_recorder::candump::format_line;
use cmor_recorder::messages::{CanFrame, FrameSource as RecordedSource};
use cmor_recorder::read_recording;
use cmor_recorder::topics::Topic;

use crate::recording::ROBOT_INTERFACE;
use cmor_scenario as scenario;

/// Why a recording could not be replayed. (Each variant's fields are what its message says.)
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum ReplayError {
    #[error(transparent)]
    Recording(#[from] cmor_recorder::RecordError),
    #[error("{path}: the recorded scenario does not load again: {source}")]
    Scenario { path: PathBuf, source: scenario::ScenarioError },
    #[error("{path}: the recorded scenario has {count} variants, not one")]
    Variants { path: PathBuf, count: usize },
    #[error("{path}: controller configuration: {source}")]
    Controller { path: PathBuf, source: cmor_config_file::ConfigError },
    #[error("{path}: /can/robot message {index}: {reason}")]
    Frame { path: PathBuf, index: usize, reason: String },
}

/// The first place where replayed and recorded outputs part.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Divergence {
    /// Run time of the output.
    pub at: Duration,
    /// Index among the controller's output frames.
    pub output_index: u64,
    /// candump lines; `None` where one side sent nothing.
    pub recorded: Option<String>,
    /// (See `recorded`.)
    pub replayed: Option<String>,
}

/// What a replay found.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayResult {
    /// The law the recording ran.
    pub recorded_law: String,
    /// The law replayed.
    pub replayed_law: String,
    /// Frames of the other nodes fed into the controller.
    pub frames_fed: u64,
    /// The controller's frames in the recording.
    pub recorded_outputs: u64,
    /// The replayed controller's frames.
    pub replayed_outputs: u64,
    /// Output positions where both sides sent a frame and the frames differ.
    pub mismatched: u64,
    /// Where they first part.
    pub first_divergence: Option<Divergence>,
    /// Why the recording ends early, if it does.
    pub truncated: Option<String>,
    /// Corrupt parts of the recording, skipped.
    pub damage: Vec<String>,
    /// Run time compared, and the run's length: outputs are compared only as far as the
    /// recording holds every frame.
    pub compared_s: f64,
    /// (See `compared_s`.)
    pub duration_s: f64,
    /// Whether the recording holds every frame of the run.
    pub whole: bool,
}

/// What a replay concludes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReplayVerdict {
    /// Every output frame matches a whole recording.
    Identical,
    /// The outputs part at this output frame.
    Diverged {
        /// Index among the controller's output frames.
        output_index: u64,
    },
    /// The recording is cut short or damaged; as far as it goes the outputs match.
    Incomplete {
        /// How much of the run was compared.
        compared_percent: f64,
    },
}

impl ReplayResult {
    /// What it concludes.
    pub fn verdict(&self) -> ReplayVerdict {
        match (&self.first_divergence, self.whole) {
            (Some(d), _) => ReplayVerdict::Diverged { output_index: d.output_index },
            (None, true) => ReplayVerdict::Identical,
            (None, false) => ReplayVerdict::Incomplete {
                compared_percent: 100.0 * self.compared_s / self.duration_s.max(f64::MIN_POSITIVE),
            },
        }
    }

    /// Whether every output matches a whole recording.
    pub fn identical(&self) -> bool {
        self.verdict() == ReplayVerdict::Identical
    }
}

impl fmt::Display for ReplayResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "replay: law {} (recorded with {})", self.replayed_law, self.recorded_law)?;
        writeln!(f, "  frames fed to the controller: {}", self.frames_fed)?;
        writeln!(f, "  controller outputs: recorded {}, replayed {}", self.recorded_outputs, self.replayed_outputs)?;
        if let Some(reason) = &self.truncated {
            writeln!(f, "  the recording is cut short: {reason}")?;
        }
        for damage in &self.damage {
            writeln!(f, "  the recording is damaged {damage}: skipped")?;
        }
        match (&self.first_divergence, self.verdict()) {
            (Some(d), _) => {
                writeln!(
                    f,
                    "  DIVERGED at frame {} (t = {:.6} s): {} mismatched frames",
                    d.output_index,
                    d.at.as_secs_f64(),
                    self.mismatched
                )?;
                writeln!(f, "    recorded: {}", d.recorded.as_deref().unwrap_or("(nothing)"))?;
                writeln!(f, "    replayed: {}", d.replayed.as_deref().unwrap_or("(nothing)"))
            }
            (None, ReplayVerdict::Incomplete { compared_percent }) => writeln!(
                f,
                "  INCOMPLETE recording: {compared_percent:.1} % of the run compared ({:.3} of {:.3} s), identical as far as it goes",
                self.compared_s, self.duration_s
            ),
            (None, _) => writeln!(f, "  identical: every output frame matches the recording"),
        }
    }
}

fn to_frame(message: &CanFrame) -> Result<Frame, String> {
    let id = if message.is_extended { CanId::extended(message.id) } else { CanId::standard(message.id as u16) }
        .map_err(|e| e.to_string())?;
    if message.dlc as usize != message.data.len() {
        return Err(format!("dlc {} but {} data bytes", message.dlc, message.data.len()));
    }
    Frame::new(id, &message.data).map_err(|e| e.to_string())
}

/// Compares the two output streams frame by frame in order, keeping the first divergence.
/// Streams, not cycles: on the arbitrated bus a frame is recorded when its last bit crosses,
/// after the cycle that sent it, and may fall into the next cycle's window.
#[derive(Default)]
struct Comparison {
    recorded: VecDeque<(Duration, Frame)>,
    replayed: VecDeque<(Duration, Frame)>,
    compared: u64,
    mismatched: u64,
    first: Option<Divergence>,
}

impl Comparison {
    /// Compare what both streams hold; with `finish`, also what one side has and the other lacks.
    fn compare(&mut self, finish: bool) {
        let line = |(at, frame): &(Duration, Frame)| format_line(*at, ROBOT_INTERFACE, frame);
        loop {
            let (r, p) = match (self.recorded.front(), self.replayed.front()) {
                (Some(_), Some(_)) => (self.recorded.pop_front(), self.replayed.pop_front()),
                (None, None) => return,
                _ if !finish => return,
                _ => (self.recorded.pop_front(), self.replayed.pop_front()),
            };
            if r.as_ref().map(|(_, f)| f) != p.as_ref().map(|(_, f)| f) {
                if r.is_some() && p.is_some() {
                    self.mismatched += 1;
                }
                let at = r.as_ref().or(p.as_ref()).map_or(Duration::ZERO, |(at, _)| *at);
                self.first.get_or_insert_with(|| Divergence {
                    at,
                    output_index: self.compared,
                    recorded: r.as_ref().map(line),
                    replayed: p.as_ref().map(line),
                });
            }
            self.compared += 1;
        }
    }
}

/// The recorded frames fed so far, and the outputs counted.
#[derive(Default)]
struct Feed {
    next: usize,
    frames_fed: u64,
    recorded_outputs: u64,
    replayed_outputs: u64,
}

impl Feed {
    /// Feed the controller (where given) the other nodes' frames recorded up to `limit`, and
    /// queue its recorded and replayed outputs for comparison.
    fn until(
        &mut self,
        limit: Duration,
        messages: &[(Duration, CanFrame)],
        mut controller: Option<&mut Controller>,
        comparison: &mut Comparison,
        path: &Path,
    ) -> Result<(), ReplayError> {
        while let Some((at, message)) = messages.get(self.next) {
            if *at > limit {
                break;
            }
            let frame = to_frame(message).map_err(|reason| ReplayError::Frame {
                path: path.to_path_buf(),
                index: self.next,
                reason,
            })?;
            self.next += 1;
            if message.source() == RecordedSource::Controller {
                comparison.recorded.push_back((*at, frame));
                self.recorded_outputs += 1;
            } else if let Some(controller) = controller.as_deref_mut() {
                self.frames_fed += 1;
                // The recorded controller counted what it could not decode; so does this one.
                let _ = controller.handle(&frame, *at);
                while let Some(frame) = controller.poll_transmit() {
                    comparison.replayed.push_back((*at, frame));
                    self.replayed_outputs += 1;
                }
            }
        }
        Ok(())
    }
}

/// Replay the recording at `mcap_path`, with `law` instead of the recorded one if given.
pub fn replay(mcap_path: &Path, law: Option<LawKind>) -> Result<ReplayResult, ReplayError> {
    let path = mcap_path.to_path_buf();
    let recording = read_recording(mcap_path)?;
    let resolved = recording.metadata_entry("scenario", "resolved_toml")?;
    let source = recording.metadata_entry("scenario", "source")?;
    let variants = scenario::parse_until(resolved, Path::new(source), &crate::interrupt::STOP)
        .map_err(|source| ReplayError::Scenario { path: path.clone(), source })?;
    let [variant] = variants.as_slice() else {
        return Err(ReplayError::Variants { path, count: variants.len() });
    };
    let recorded_law = variant.scenario.controller.law;
    let scenario = match law {
        Some(law) => variant.scenario.with_law(law),
        None => variant.scenario.clone(),
    };
    let mut controller = Controller::new(scenario.controller_config())
        .map_err(|source| ReplayError::Controller { path: path.clone(), source })?;
    let messages = recording.decode::<CanFrame>(Topic::RobotBus)?;
    let period = scenario.control_period();
    let mut comparison = Comparison::default();
    let arbitrated = scenario.bus.model == cmor_bus::BusModel::Arbitrated;
    let mut feed = Feed::default();
    let last_at = messages.last().map_or(Duration::ZERO, |(at, _)| *at);
    // Only cycles the recording holds whole: all of them, or those before the first damage
    // or the cut (the cycle a cut falls in is partial).
    let whole_until = recording.whole_until();
    let mut compared_until: Option<Duration> = None;
    let mut k: u32 = 0;
    loop {
        if crate::interrupt::requested() {
            break;
        }
        let now = period * k;
        let complete = match whole_until {
            None => now <= last_at,
            Some(until) => now + period <= until,
        };
        if !complete {
            break;
        }
        compared_until = Some(now);
        k += 1;
        // Lockstep's order within a cycle: on the instant bus the tick, then the frames of its
        // cycle (they cross at its start); on the arbitrated bus the frames that crossed up to
        // the tick first (one ending on the tick belongs to the cycle before), then the tick.
        if arbitrated {
            feed.until(now, &messages, Some(&mut controller), &mut comparison, &path)?;
        }
        controller.tick(now);
        while let Some(frame) = controller.poll_transmit() {
            comparison.replayed.push_back((now, frame));
            feed.replayed_outputs += 1;
        }
        if !arbitrated {
            feed.until(now, &messages, Some(&mut controller), &mut comparison, &path)?;
        }
        comparison.compare(false);
    }
    // On the arbitrated bus the last tick's frames cross after it: what the controller put on
    // the bus within the next period is compared with them, and what is left on either side
    // after the last tick (frames still queued when the recording ends, answers to frames not
    // fed) is not a divergence.
    if arbitrated && let Some(until) = compared_until {
        feed.until(until + period, &messages, None, &mut comparison, &path)?;
        comparison.compare(false);
        comparison.recorded.retain(|(at, _)| *at <= until);
        comparison.replayed.retain(|(at, _)| *at < until);
    }
    let Feed { frames_fed, recorded_outputs, replayed_outputs, .. } = feed;
    comparison.compare(true);
    Ok(ReplayResult {
        recorded_law: recorded_law.name().to_string(),
        replayed_law: scenario.controller.law.name().to_string(),
        frames_fed,
        recorded_outputs,
        replayed_outputs,
        mismatched: comparison.mismatched,
        first_divergence: comparison.first,
        truncated: recording.truncated.clone(),
        damage: recording.damage.iter().map(ToString::to_string).collect(),
        compared_s: compared_until.map_or(0.0, |t| (t + period).as_secs_f64()).min(scenario.duration_s),
        duration_s: scenario.duration_s,
        whole: whole_until.is_none() && !messages.is_empty(),
    })
}
