//! The CANopen master's side of start-up and supervision, as a real master does it: reset the
//! nodes' communication and wait for their boot-ups; check each node is what the network
//! description says (device type, identity); configure it by SDO while it is pre-operational
//! (modes, options, ramps, heartbeats, and the PDOs by CiA 301's sequence), reading back what
//! matters; then drive each CiA 402 drive through its enable sequence from its statusword.
//!
//! Every request has a timeout and is sent again a few times; an abort ends start-up with the
//! object's name, except where an optional object has a fallback (no 0x6085: quick stop on the
//! profile deceleration 0x6084 instead; no 0x6502: the mode is checked on 0x6061 only).

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::Frame;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::heartbeat::{CONSUMER_TIME_INDEX, ConsumerEntry, PRODUCER_TIME_INDEX};
use cmor_protocol::cia301::nmt::{NmtCommand, NmtFrame, NmtTarget};
use cmor_protocol::cia301::pdo::PdoLayout;
use cmor_protocol::cia301::pdo_parameters::COB_ID_INVALID;
use cmor_protocol::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse, abort};
use cmor_protocol::cia301::sdo_block::BlockSegment;
use cmor_protocol::cia402::{AbortConnectionOption, ModeOfOperation, QuickStopOption, objects};
use cmor_protocol::dcf::ParameterValue;
use cmor_protocol::eds_names::ObjectNames;
use cmor_protocol::network::RobotNetwork;
use cmor_protocol::robot::{
    DRIVE_RPDO1, DRIVE_TPDO1, DRIVE_TPDO2, FORCE_TPDO1, GYRO_TPDO1, POSE_TPDO1, POSE_TPDO2, Wheel,
};

use crate::config::NetworkConfig;
use crate::sdo_client::{LongSdoTransfer, LongTransfer, Progress};

/// What a read-back compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckKind {
    /// 0x1000: not a CiA 402 drive.
    DeviceType,
    /// 0x1018: not the drive the description names.
    Identity,
    /// 0x6502: the drive does not offer cyclic synchronous velocity.
    SupportedModes,
    /// 0x6061 after writing 0x6060: the drive did not take the mode.
    ModeDisplay,
    /// A PDO parameter read back differs from what was written.
    ReadBack,
    /// The drive's factor group (0x6091 gear ratio, 0x608F encoder resolution) disagrees with
    /// the units [network.drives.units] describes.
    Units,
}

/// Why start-up could not complete: the node and object (`index`:`sub`) at fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[allow(missing_docs)]
pub enum ConfigurationFailure {
    /// The node answered with an SDO abort (CiA 301 table 22 code).
    Rejected { node: u8, index: u16, sub: u8, abort_code: u32 },
    /// The node did not answer, however often the request was sent.
    Timeout { node: u8, index: u16, sub: u8 },
    /// The node's value is not what start-up needs or wrote.
    Mismatch { node: u8, index: u16, sub: u8, check: CheckKind, expected: u32, found: u32 },
}

/// The name CiA 301/402 give an object of this robot's nodes, for messages.
pub fn object_name(index: u16, sub: u8) -> &'static str {
    match (index, sub) {
        (0x1000, _) => "device type",
        (0x1018, 1) => "vendor-ID",
        (0x1018, 2) => "product code",
        (0x1018, 3) => "revision number",
        (0x1016, _) => "consumer heartbeat time",
        (0x1017, _) => "producer heartbeat time",
        (0x1400..=0x15FF, 1) | (0x1800..=0x19FF, 1) => "PDO COB-ID",
        (0x1400..=0x15FF, 2) | (0x1800..=0x19FF, 2) => "PDO transmission type",
        (0x1800..=0x19FF, 5) => "PDO event timer",
        (0x1600..=0x17FF, 0) | (0x1A00..=0x1BFF, 0) => "PDO number of mapped objects",
        (0x1600..=0x17FF, _) | (0x1A00..=0x1BFF, _) => "PDO mapped object",
        (objects::CONTROLWORD, _) => "controlword",
        (objects::ABORT_CONNECTION_OPTION_CODE, _) => "abort connection option code",
        (objects::QUICK_STOP_OPTION_CODE, _) => "quick stop option code",
        (objects::MODES_OF_OPERATION, _) => "modes of operation",
        (objects::MODES_OF_OPERATION_DISPLAY, _) => "modes of operation display",
        (objects::PROFILE_DECELERATION, _) => "profile deceleration",
        (objects::QUICK_STOP_DECELERATION, _) => "quick stop deceleration",
        (objects::SUPPORTED_DRIVE_MODES, _) => "supported drive modes",
        (objects::GEAR_RATIO, 1) => "gear ratio: motor revolutions",
        (objects::GEAR_RATIO, _) => "gear ratio: shaft revolutions",
        (objects::POSITION_ENCODER_RESOLUTION, 1) => "position encoder resolution: increments",
        (objects::POSITION_ENCODER_RESOLUTION, _) => "position encoder resolution: motor revolutions",
        _ => "object",
    }
}

/// What CiA 301 table 22 says an abort code means, for the ones drives send at start-up.
fn abort_meaning(code: u32) -> &'static str {
    match code {
        abort::OBJECT_DOES_NOT_EXIST => "object does not exist",
        abort::SUB_INDEX_DOES_NOT_EXIST => "sub-index does not exist",
        abort::READ_ONLY => "attempt to write a read-only object",
        abort::UNSUPPORTED_ACCESS => "unsupported access",
        abort::LENGTH_MISMATCH => "length of service parameter does not match",
        abort::VALUE_OUT_OF_RANGE => "value range of parameter exceeded",
        abort::CANNOT_MAP => "object cannot be mapped to the PDO",
        abort::MAPPING_TOO_LONG => "number and length of mapped objects exceed the PDO length",
        abort::WRONG_DEVICE_STATE => "not possible in the present device state",
        abort::COMMAND_SPECIFIER_INVALID => "command specifier not valid or unknown",
        _ => "see CiA 301 table 22",
    }
}

impl ConfigurationFailure {
    /// The node and object at fault.
    pub fn node_and_object(&self) -> (u8, ObjectAddress) {
        match *self {
            Self::Rejected { node, index, sub, .. }
            | Self::Timeout { node, index, sub }
            | Self::Mismatch { node, index, sub, .. } => (node, ObjectAddress { index, sub }),
        }
    }

    /// The message, the object named as the node's EDS names it where `names` has it (else as
    /// CiA 301/402 name it).
    pub fn describe(&self, names: Option<&ObjectNames>) -> String {
        let (_, address) = self.node_and_object();
        let name =
            names.and_then(|names| names.get(address)).unwrap_or_else(|| object_name(address.index, address.sub));
        match *self {
            Self::Rejected { node, index, sub, abort_code } => format!(
                "node 0x{node:02X} rejected SDO to 0x{index:04X}:{sub:02X} ({name}) with abort code 0x{abort_code:08X} ({})",
                abort_meaning(abort_code)
            ),
            Self::Timeout { node, index, sub } => {
                format!("node 0x{node:02X} did not answer SDO to 0x{index:04X}:{sub:02X} ({name})")
            }
            Self::Mismatch { node, index, sub, check, expected, found } => {
                let why = match check {
                    CheckKind::DeviceType => "not a CiA 402 drive",
                    CheckKind::Identity => "not the drive [network.drives.identity] describes",
                    CheckKind::SupportedModes => "no cyclic synchronous velocity mode",
                    CheckKind::ModeDisplay => "the drive did not take the mode written",
                    CheckKind::ReadBack => "the drive does not hold what was written",
                    CheckKind::Units => "the drive's factor group is not the [network.drives.units] described",
                };
                format!(
                    "node 0x{node:02X}: 0x{index:04X}:{sub:02X} ({name}) reads 0x{found:08X}, expected 0x{expected:08X}: {why}"
                )
            }
        }
    }
}

impl std::fmt::Display for ConfigurationFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe(None))
    }
}

/// What a read-back must show.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Expect {
    Equals(u32),
    /// The bits of `mask` equal `value`.
    Masked {
        mask: u32,
        value: u32,
    },
    /// Anything: the value is kept for the next step (the denominator of a ratio).
    Any,
    /// The value read before this one times the factor (a ratio's numerator).
    TimesLast(f64),
}

impl Expect {
    fn holds(self, found: u32, last: u32) -> bool {
        match self {
            Self::Equals(value) => found == value,
            Self::Masked { mask, value } => found & mask == value,
            Self::Any => true,
            Self::TimesLast(_) => found == self.expected(last),
        }
    }

    fn expected(self, last: u32) -> u32 {
        match self {
            Self::Equals(value) | Self::Masked { value, .. } => value,
            Self::Any => 0,
            Self::TimesLast(factor) => (f64::from(last) * factor).round() as u32,
        }
    }
}

/// What an absent object (abort 0x06020000 or 0x06090011) means for a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum IfAbsent {
    Fail,
    Skip,
    /// No quick-stop deceleration (0x6085): ramp on the profile deceleration (0x6084) with
    /// quick-stop option 5 instead of 6, which also holds the wheels at standstill.
    UseProfileDeceleration,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Step {
    Write {
        address: ObjectAddress,
        value: u32,
        len: u8,
        if_absent: IfAbsent,
    },
    Check {
        address: ObjectAddress,
        expect: Expect,
        check: CheckKind,
        if_absent: IfAbsent,
    },
    /// Read a text (0x1008, the device name) by segmented or block upload, for the log;
    /// optional.
    ReadText {
        address: ObjectAddress,
    },
    /// Write a text longer than four bytes (the node plan's `texts[text]`) by segmented or
    /// block download.
    WriteLong {
        address: ObjectAddress,
        text: usize,
    },
}

impl Step {
    fn address(&self) -> ObjectAddress {
        match *self {
            Self::Write { address, .. }
            | Self::Check { address, .. }
            | Self::ReadText { address }
            | Self::WriteLong { address, .. } => address,
        }
    }

    /// The expedited request of a step that has one (a long value's transfer has several).
    fn request(&self) -> Option<SdoRequest> {
        match *self {
            Self::Write { address, value, len, .. } => Some(SdoRequest::Download { address, value, len }),
            Self::Check { address, .. } => Some(SdoRequest::Upload { address }),
            Self::ReadText { .. } | Self::WriteLong { .. } => None,
        }
    }
}

fn write(index: u16, sub: u8, value: u32, len: u8) -> Step {
    Step::Write { address: ObjectAddress { index, sub }, value, len, if_absent: IfAbsent::Fail }
}

fn check(index: u16, sub: u8, expect: Expect, check: CheckKind) -> Step {
    Step::Check { address: ObjectAddress { index, sub }, expect, check, if_absent: IfAbsent::Fail }
}

/// The longest text read at start-up (a device name); a longer one is not read.
const MAX_TEXT_BYTES: usize = 256;

/// How often 0x6061 is read again while the drive switches mode.
const MODE_DISPLAY_READS: u32 = 10;

#[derive(Debug, Clone)]
struct NodePlan {
    node: NodeId,
    steps: Vec<Step>,
    next: usize,
    sent_at: Option<Duration>,
    /// Sends of the current step (timeouts, mode-display re-reads).
    attempts: u32,
    booted: bool,
    /// The last value read (for a ratio's second half).
    last_read: u32,
    /// The texts its [`Step::WriteLong`]s write.
    texts: Vec<Vec<u8>>,
    /// A long value's transfer under way.
    transfer: Option<LongTransfer>,
}

impl NodePlan {
    fn new(node: NodeId, steps: Vec<Step>) -> Self {
        Self {
            node,
            steps,
            next: 0,
            sent_at: None,
            attempts: 0,
            booted: false,
            last_read: 1,
            texts: Vec::new(),
            transfer: None,
        }
    }

    fn advance(&mut self) {
        self.next += 1;
        self.sent_at = None;
        self.attempts = 0;
        self.transfer = None;
    }
}

/// Quick-stop option configured into every drive: ramp down on the quick-stop deceleration and
/// stay in quick stop active, holding zero speed. Option 2 would end in switch on disabled, with
/// the motors unpowered: on a wall the robot must keep holding.
pub const QUICK_STOP_OPTION: QuickStopOption = QuickStopOption::RampThenStay { quick_ramp: true };

/// The quick-stop option of a drive without 0x6085: the same hold, on the profile deceleration.
pub const QUICK_STOP_OPTION_ON_PROFILE_RAMP: QuickStopOption = QuickStopOption::RampThenStay { quick_ramp: false };

/// Abort connection option configured into every drive: a drive that loses its master (its
/// heartbeat expires, or NMT takes the drive out of operational) quick-stops by itself.
pub const ABORT_CONNECTION_OPTION: AbortConnectionOption = AbortConnectionOption::QuickStop;

/// The drive profile's device type (0x1000, low word: the profile number).
const CIA_402: u32 = 402;

/// The CiA 301 PDO configuration sequence for one PDO, then its read-back: invalidate, type,
/// (event timer), mapping count 0, entries, count, valid.
fn pdo_steps(comm_index: u16, cob_id: u32, transmission: u8, event_timer_ms: u16, layout: &PdoLayout) -> Vec<Step> {
    let mapping_index = comm_index + 0x200;
    let entries: Vec<u32> = layout.objects.iter().map(|o| o.mapping_entry()).collect();
    let mut steps =
        vec![write(comm_index, 1, cob_id | COB_ID_INVALID, 4), write(comm_index, 2, transmission.into(), 1)];
    if event_timer_ms > 0 {
        steps.push(write(comm_index, 5, event_timer_ms.into(), 2));
    }
    steps.push(write(mapping_index, 0, 0, 1));
    steps.extend(entries.iter().enumerate().map(|(i, &entry)| write(mapping_index, i as u8 + 1, entry, 4)));
    steps.push(write(mapping_index, 0, entries.len() as u32, 1));
    steps.push(write(comm_index, 1, cob_id, 4));
    steps.extend(read_back(comm_index, cob_id, Some(transmission), &entries));
    steps
}

/// Read-back of a PDO's identifier (bit 31 clear: valid), type and mapping.
fn read_back(comm_index: u16, cob_id: u32, transmission: Option<u8>, entries: &[u32]) -> Vec<Step> {
    let mapping_index = comm_index + 0x200;
    let mut steps =
        vec![check(comm_index, 1, Expect::Masked { mask: COB_ID_INVALID | 0x7FF, value: cob_id }, CheckKind::ReadBack)];
    if let Some(transmission) = transmission {
        steps.push(check(comm_index, 2, Expect::Equals(transmission.into()), CheckKind::ReadBack));
    }
    steps.push(check(mapping_index, 0, Expect::Equals(entries.len() as u32), CheckKind::ReadBack));
    steps.extend(
        entries
            .iter()
            .enumerate()
            .map(|(i, &entry)| check(mapping_index, i as u8 + 1, Expect::Equals(entry), CheckKind::ReadBack)),
    );
    steps
}

/// Where start-up is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StartUp {
    /// Reset communication not sent yet.
    Reset,
    /// Waiting for boot-ups since then.
    Booting { since: Duration },
    /// SDO configuration.
    Configuring,
}

/// Resets, checks and configures every node by SDO, one outstanding request per node, all
/// nodes in parallel.
#[derive(Debug, Clone)]
pub struct ConfigurationClient {
    plans: Vec<NodePlan>,
    timeout: Duration,
    retries: u8,
    boot_timeout: Duration,
    start_up: StartUp,
    /// How long values go.
    long_sdo: LongSdoTransfer,
    /// Every value written and confirmed, in order: node, object, value.
    written: Vec<(NodeId, ObjectAddress, ParameterValue)>,
    /// Each drive's name (0x1008), where it has one.
    device_names: Vec<(NodeId, String)>,
}

impl ConfigurationClient {
    /// Start-up of the network `config` describes on the wire `network`, from its first step.
    pub fn new(config: &NetworkConfig, network: &RobotNetwork) -> Self {
        let drives = &config.drives;
        let units = network.drive_units();
        let heartbeat = write(PRODUCER_TIME_INDEX, 0, u32::from(config.heartbeat_period_ms), 2);
        let consumer = ConsumerEntry { producer: network.controller(), time_ms: config.heartbeat_timeout_ms };
        let mut plans: Vec<NodePlan> = Wheel::ALL
            .iter()
            .map(|&wheel| {
                let node = network.drive(wheel);
                let n = u32::from(node.get());
                let mut steps =
                    vec![check(0x1000, 0, Expect::Masked { mask: 0xFFFF, value: CIA_402 }, CheckKind::DeviceType)];
                let identity = drives.identity;
                for (sub, expected) in [(1, identity.vendor_id), (2, identity.product_code), (3, identity.revision)] {
                    if let Some(expected) = expected {
                        steps.push(check(0x1018, sub, Expect::Equals(expected), CheckKind::Identity));
                    }
                }
                steps.push(Step::ReadText { address: ObjectAddress { index: 0x1008, sub: 0 } });
                // Where the drive states its gear and encoder (CiA 402 factor group), they must
                // be what the description's units assume.
                let optional = |index, sub, expect| Step::Check {
                    address: ObjectAddress { index, sub },
                    expect,
                    check: CheckKind::Units,
                    if_absent: IfAbsent::Skip,
                };
                steps.push(optional(objects::GEAR_RATIO, 2, Expect::Any));
                steps.push(optional(objects::GEAR_RATIO, 1, Expect::TimesLast(drives.units.gear_ratio)));
                if drives.units.encoder_counts_per_rev > 0 {
                    let counts = f64::from(drives.units.encoder_counts_per_rev);
                    steps.push(optional(objects::POSITION_ENCODER_RESOLUTION, 2, Expect::Any));
                    steps.push(optional(objects::POSITION_ENCODER_RESOLUTION, 1, Expect::TimesLast(counts)));
                }
                steps.extend([
                    Step::Check {
                        address: ObjectAddress { index: objects::SUPPORTED_DRIVE_MODES, sub: 0 },
                        expect: Expect::Masked { mask: 1 << 8, value: 1 << 8 },
                        check: CheckKind::SupportedModes,
                        if_absent: IfAbsent::Skip,
                    },
                    write(objects::MODES_OF_OPERATION, 0, u32::from(ModeOfOperation::CSV_CODE as u8), 1),
                    check(
                        objects::MODES_OF_OPERATION_DISPLAY,
                        0,
                        Expect::Equals(u32::from(ModeOfOperation::CSV_CODE as u8)),
                        CheckKind::ModeDisplay,
                    ),
                    Step::Write {
                        address: ObjectAddress { index: objects::QUICK_STOP_DECELERATION, sub: 0 },
                        value: units.acceleration_counts(config.quick_stop_decel_rad_s2),
                        len: 4,
                        if_absent: IfAbsent::UseProfileDeceleration,
                    },
                    write(objects::QUICK_STOP_OPTION_CODE, 0, u32::from(QUICK_STOP_OPTION.code() as u16), 2),
                    write(
                        objects::ABORT_CONNECTION_OPTION_CODE,
                        0,
                        u32::from(ABORT_CONNECTION_OPTION.code() as u16),
                        2,
                    ),
                    heartbeat,
                    write(CONSUMER_TIME_INDEX, 1, consumer.to_u32(), 4),
                ]);
                steps.extend(pdo_steps(0x1400, 0x200 + n, drives.rpdo_transmission_type, 0, &DRIVE_RPDO1));
                let (tpdo_type, timer) = (drives.tpdo_transmission_type, drives.tpdo_event_timer_ms);
                steps.extend(pdo_steps(0x1800, 0x180 + n, tpdo_type, timer, &DRIVE_TPDO1));
                steps.extend(pdo_steps(0x1801, 0x280 + n, tpdo_type, timer, &DRIVE_TPDO2));
                let mut texts = Vec::new();
                for parameter in &drives.parameters {
                    let address = ObjectAddress { index: parameter.index, sub: parameter.sub };
                    steps.push(match (&parameter.text, parameter.value, parameter.bytes) {
                        (Some(text), ..) if text.len() > 4 => {
                            texts.push(text.as_bytes().to_vec());
                            Step::WriteLong { address, text: texts.len() - 1 }
                        }
                        (Some(text), ..) => {
                            let mut value = [0u8; 4];
                            value[..text.len()].copy_from_slice(text.as_bytes());
                            write(address.index, address.sub, u32::from_le_bytes(value), text.len() as u8)
                        }
                        (None, value, bytes) => {
                            write(address.index, address.sub, value.unwrap_or(0), bytes.unwrap_or(4))
                        }
                    });
                }
                let mut plan = NodePlan::new(node, steps);
                plan.texts = texts;
                plan
            })
            .collect();
        // The sensor nodes' PDOs are fixed; what they map is read back against what is decoded.
        for wheel in Wheel::ALL {
            let node = network.force_sensor(wheel);
            let entries: Vec<u32> = FORCE_TPDO1.objects.iter().map(|o| o.mapping_entry()).collect();
            let mut steps = vec![heartbeat];
            steps.extend(read_back(0x1800, 0x180 + u32::from(node.get()), None, &entries));
            plans.push(NodePlan::new(node, steps));
        }
        let pose = network.pose_source();
        let mut steps = vec![heartbeat];
        for (comm_index, base, layout) in [(0x1800, 0x180, &POSE_TPDO1), (0x1801, 0x280, &POSE_TPDO2)] {
            let entries: Vec<u32> = layout.objects.iter().map(|o| o.mapping_entry()).collect();
            steps.extend(read_back(comm_index, base + u32::from(pose.get()), None, &entries));
        }
        plans.push(NodePlan::new(pose, steps));
        // The gyro samples on SYNC (transmission type 1), as the encoders it is compared with.
        if let Some(gyro) = network.gyro() {
            let entries: Vec<u32> = GYRO_TPDO1.objects.iter().map(|o| o.mapping_entry()).collect();
            let mut steps = vec![heartbeat];
            steps.extend(read_back(0x1800, 0x180 + u32::from(gyro.get()), Some(1), &entries));
            plans.push(NodePlan::new(gyro, steps));
        }
        Self {
            plans,
            timeout: Duration::from_millis(u64::from(config.sdo_timeout_ms)),
            retries: config.sdo_retries,
            boot_timeout: Duration::from_millis(u64::from(config.boot_timeout_ms)),
            start_up: StartUp::Reset,
            long_sdo: config.long_sdo_transfer,
            written: Vec::new(),
            device_names: Vec::new(),
        }
    }

    /// Whether start-up writes this object of this node.
    pub fn configures(&self, node: NodeId, address: ObjectAddress) -> bool {
        self.plans.iter().any(|plan| {
            plan.node == node
                && plan
                    .steps
                    .iter()
                    .any(|s| matches!(s, Step::Write { .. } | Step::WriteLong { .. }) && s.address() == address)
        })
    }

    /// Every value written and confirmed so far, in order (a later write of an object replaces
    /// an earlier one): the record a DCF is made from.
    pub fn written(&self) -> &[(NodeId, ObjectAddress, ParameterValue)] {
        &self.written
    }

    /// Each drive's name as it gave it (0x1008, by segmented or block upload), where it has one.
    pub fn device_names(&self) -> &[(NodeId, String)] {
        &self.device_names
    }

    /// Whether every node is configured.
    pub fn is_done(&self) -> bool {
        self.start_up == StartUp::Configuring && self.plans.iter().all(|plan| plan.next >= plan.steps.len())
    }

    /// A node announced its boot-up.
    pub fn on_boot_up(&mut self, node: NodeId) {
        if let Some(plan) = self.plans.iter_mut().find(|plan| plan.node == node) {
            plan.booted = true;
        }
    }

    /// Send what is due; fail on a request that went unanswered every time.
    pub fn poll(&mut self, now: Duration, out: &mut VecDeque<Frame>) -> Result<(), ConfigurationFailure> {
        match self.start_up {
            StartUp::Reset => {
                // Every node's communication to its power-on state, so that what is configured
                // next is all there is, and each announces itself when ready.
                out.push_back(NmtFrame { command: NmtCommand::ResetCommunication, target: NmtTarget::All }.encode());
                self.start_up = StartUp::Booting { since: now };
                return Ok(());
            }
            StartUp::Booting { since } => {
                let all_booted = self.plans.iter().all(|plan| plan.booted);
                if !all_booted && now.saturating_sub(since) < self.boot_timeout {
                    return Ok(());
                }
                for plan in self.plans.iter().filter(|plan| !plan.booted) {
                    tracing::warn!(
                        node = plan.node.get(),
                        "no boot-up after reset communication; configuring it anyway"
                    );
                }
                self.start_up = StartUp::Configuring;
            }
            StartUp::Configuring => {}
        }
        for plan in &mut self.plans {
            let Some(step) = plan.steps.get(plan.next) else {
                continue;
            };
            let due = match plan.sent_at {
                None => true,
                Some(sent) if now > sent + self.timeout => {
                    if plan.attempts > u32::from(self.retries) {
                        let address = step.address();
                        return Err(ConfigurationFailure::Timeout {
                            node: plan.node.get(),
                            index: address.index,
                            sub: address.sub,
                        });
                    }
                    tracing::warn!(node = plan.node.get(), object = %step.address(), "SDO unanswered; sending it again");
                    true
                }
                Some(_) => false,
            };
            if due {
                // A long value's transfer starts again from its initiate.
                let frame = match (step.request(), *step) {
                    (Some(request), _) => request.encode(plan.node),
                    (None, Step::WriteLong { address, text }) => {
                        let data = plan.texts[text].clone();
                        plan.transfer
                            .insert(LongTransfer::download(address, self.long_sdo, data))
                            .start()
                            .encode(plan.node)
                    }
                    (None, _) => {
                        let address = step.address();
                        let transfer = LongTransfer::upload(address, self.long_sdo, MAX_TEXT_BYTES);
                        plan.transfer.insert(transfer).start().encode(plan.node)
                    }
                };
                out.push_back(frame);
                plan.sent_at = Some(now);
                plan.attempts += 1;
            }
        }
        Ok(())
    }

    /// A response from `server`; the node's next step is sent at once.
    pub fn on_response(
        &mut self,
        server: NodeId,
        response: SdoResponse,
        now: Duration,
        out: &mut VecDeque<Frame>,
    ) -> Result<(), ConfigurationFailure> {
        let Some(plan) = self.plans.iter_mut().find(|plan| plan.node == server) else {
            return Ok(());
        };
        let Some(&step) = plan.steps.get(plan.next) else {
            return Ok(());
        };
        let address = step.address();
        if matches!(step, Step::ReadText { .. } | Step::WriteLong { .. }) {
            let Some(transfer) = plan.transfer.as_mut() else { return Ok(()) };
            let progress = transfer.on_response(response);
            return self.on_progress(server, progress, now, out);
        }
        if response.address() != address || plan.sent_at.is_none() {
            return Ok(());
        }
        let node = server.get();
        let absent = |code| code == abort::OBJECT_DOES_NOT_EXIST || code == abort::SUB_INDEX_DOES_NOT_EXIST;
        match (step, response) {
            (Step::Write { value, .. }, SdoResponse::DownloadDone { .. }) => {
                self.written.push((server, address, ParameterValue::Number(value)));
                plan.advance();
            }
            (Step::Check { expect, check, .. }, SdoResponse::Uploaded { value, .. }) => {
                if expect.holds(value, plan.last_read) {
                    plan.last_read = value;
                    plan.advance();
                } else if check == CheckKind::ModeDisplay && plan.attempts < MODE_DISPLAY_READS {
                    // The drive may still be switching: read again next cycle.
                    plan.sent_at = Some(now.saturating_sub(self.timeout));
                    return Ok(());
                } else {
                    return Err(ConfigurationFailure::Mismatch {
                        node,
                        index: address.index,
                        sub: address.sub,
                        check,
                        expected: expect.expected(plan.last_read),
                        found: value,
                    });
                }
            }
            (Step::Write { if_absent, .. } | Step::Check { if_absent, .. }, SdoResponse::Abort { code, .. })
                if absent(code) && if_absent != IfAbsent::Fail =>
            {
                tracing::info!(node, object = %address, name = object_name(address.index, address.sub), "optional object absent");
                if if_absent == IfAbsent::UseProfileDeceleration
                    && let Step::Write { value, .. } = step
                {
                    let option = u32::from(QUICK_STOP_OPTION_ON_PROFILE_RAMP.code() as u16);
                    for later in &mut plan.steps[plan.next..] {
                        if let Step::Write { address, value, .. } = later
                            && address.index == objects::QUICK_STOP_OPTION_CODE
                        {
                            *value = option;
                        }
                    }
                    plan.steps.insert(plan.next + 1, write(objects::PROFILE_DECELERATION, 0, value, 4));
                }
                plan.advance();
            }
            (_, SdoResponse::Abort { code, .. }) => {
                return Err(ConfigurationFailure::Rejected {
                    node,
                    index: address.index,
                    sub: address.sub,
                    abort_code: code,
                });
            }
            // An answer of the wrong kind (e.g. a segmented upload where a value was due).
            _ => return Ok(()),
        }
        self.poll(now, out)
    }

    /// Whether the next frame from `server` is a segment of a block upload under way.
    pub fn takes_block_segments(&self, server: NodeId) -> bool {
        self.plans
            .iter()
            .any(|plan| plan.node == server && plan.transfer.as_ref().is_some_and(LongTransfer::takes_segments))
    }

    /// A block upload's segment from `server`.
    pub fn on_block_segment(
        &mut self,
        server: NodeId,
        segment: BlockSegment,
        now: Duration,
        out: &mut VecDeque<Frame>,
    ) -> Result<(), ConfigurationFailure> {
        let Some(transfer) =
            self.plans.iter_mut().find(|plan| plan.node == server).and_then(|plan| plan.transfer.as_mut())
        else {
            return Ok(());
        };
        let progress = transfer.on_segment(segment);
        self.on_progress(server, progress, now, out)
    }

    /// A long value's transfer moved on: send what it needs; at its end, take the value and
    /// go on with the next step.
    fn on_progress(
        &mut self,
        server: NodeId,
        progress: Progress,
        now: Duration,
        out: &mut VecDeque<Frame>,
    ) -> Result<(), ConfigurationFailure> {
        let Some(plan) = self.plans.iter_mut().find(|plan| plan.node == server) else { return Ok(()) };
        let Some(&step) = plan.steps.get(plan.next) else { return Ok(()) };
        let address = step.address();
        let node = server.get();
        match progress {
            Progress::Continue(frames) => {
                if !frames.is_empty() {
                    plan.sent_at = Some(now);
                }
                out.extend(frames.into_iter().map(|frame| frame.encode(server)));
                return Ok(());
            }
            Progress::Done(value, last) => {
                out.extend(last.map(|frame| frame.encode(server)));
                match step {
                    Step::ReadText { .. } => {
                        let name = String::from_utf8_lossy(&value).trim_end_matches('\0').to_string();
                        tracing::info!(node, name, "device name (0x1008)");
                        self.device_names.push((server, name));
                    }
                    Step::WriteLong { text, .. } => {
                        let text = String::from_utf8_lossy(&plan.texts[text]).into_owned();
                        self.written.push((server, address, ParameterValue::Text(text)));
                    }
                    Step::Write { .. } | Step::Check { .. } => {}
                }
                plan.advance();
            }
            Progress::Failed { code, abort } => {
                out.extend(abort.map(|frame| frame.encode(server)));
                if let Step::WriteLong { .. } = step {
                    return Err(ConfigurationFailure::Rejected {
                        node,
                        index: address.index,
                        sub: address.sub,
                        abort_code: code,
                    });
                }
                // The name is for the log: a drive without one (or refusing it) starts anyway.
                tracing::info!(node, abort_code = format_args!("0x{code:08X}"), "no device name (0x1008)");
                plan.advance();
            }
        }
        self.poll(now, out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmor_protocol::cia301::nmt::NmtFrame;

    fn client() -> ConfigurationClient {
        let config = NetworkConfig::default();
        ConfigurationClient::new(&config, &RobotNetwork::default())
    }

    /// Reset, then every node boots: the first SDO requests are out.
    fn booted(client: &mut ConfigurationClient, out: &mut VecDeque<Frame>) {
        client.poll(Duration::ZERO, out).unwrap();
        let reset = out.pop_front().unwrap();
        assert_eq!(
            NmtFrame::decode(&reset).unwrap(),
            NmtFrame { command: NmtCommand::ResetCommunication, target: NmtTarget::All }
        );
        for node in RobotNetwork::default().ids().all().map(|(node, _)| node) {
            client.on_boot_up(node);
        }
        client.poll(Duration::ZERO, out).unwrap();
    }

    /// The drives' name in the scripted answers: longer than one segment.
    const NAME: &str = "VR-30 servo drive";

    /// Answers every request as the CMo-R's nodes would (a read gives what start-up expects).
    fn answer(client: &mut ConfigurationClient, out: &mut VecDeque<Frame>) -> usize {
        let mut rounds = 0;
        // Bytes of the name each node has sent.
        let mut name_sent = std::collections::HashMap::<NodeId, usize>::new();
        while !client.is_done() {
            rounds += 1;
            let requests: Vec<Frame> = out.drain(..).collect();
            assert!(!requests.is_empty(), "stalled");
            for frame in requests {
                let server = NodeId::new((frame.id().raw() - 0x600) as u8).unwrap();
                let response = match SdoRequest::decode(&frame).unwrap() {
                    SdoRequest::Download { address, .. } => SdoResponse::DownloadDone { address },
                    SdoRequest::Upload { address } => {
                        let plan = client.plans.iter().find(|p| p.node == server).unwrap();
                        match plan.steps[plan.next] {
                            Step::Check { expect, .. } => {
                                let value = if expect == Expect::Any { 1 } else { expect.expected(plan.last_read) };
                                SdoResponse::Uploaded { address, value, len: 4 }
                            }
                            Step::ReadText { .. } => {
                                name_sent.insert(server, 0);
                                SdoResponse::UploadInitiated { address, size: NAME.len() as u32 }
                            }
                            Step::Write { .. } | Step::WriteLong { .. } => panic!("an upload for a write"),
                        }
                    }
                    // The name in segments of seven bytes.
                    SdoRequest::UploadSegment { toggle } => {
                        let sent = name_sent.entry(server).or_default();
                        let rest = &NAME.as_bytes()[*sent..];
                        let n = rest.len().min(7);
                        *sent += n;
                        let mut data = [0u8; 7];
                        data[..n].copy_from_slice(&rest[..n]);
                        SdoResponse::UploadSegment { toggle, data, len: n as u8, last: n == rest.len() }
                    }
                    other => panic!("{other:?}"),
                };
                client.on_response(server, response, Duration::ZERO, out).unwrap();
            }
        }
        rounds
    }

    #[test]
    fn start_up_resets_waits_for_boot_ups_then_configures_every_node() {
        let mut client = client();
        let mut out = VecDeque::new();
        client.poll(Duration::ZERO, &mut out).unwrap();
        out.clear();
        // Nothing until the boot-ups (or the boot timeout).
        client.poll(Duration::from_millis(10), &mut out).unwrap();
        assert!(out.is_empty());
        for node in RobotNetwork::default().ids().all().map(|(node, _)| node) {
            client.on_boot_up(node);
        }
        client.poll(Duration::from_millis(20), &mut out).unwrap();
        // One outstanding request for each of the 9 nodes.
        assert_eq!(out.len(), 9);
        assert!(answer(&mut client, &mut out) > 30, "the PDO sequences are in it");
        // Each drive's name, read in three segments.
        let names: Vec<&str> = client.device_names().iter().map(|(_, name)| name.as_str()).collect();
        assert_eq!(names, [NAME; 4]);
    }

    #[test]
    fn drives_are_remapped_by_the_cia301_sequence() {
        let mut client = client();
        let mut out = VecDeque::new();
        booted(&mut client, &mut out);
        let plan = &client.plans[0];
        let tpdo1: Vec<(u16, u8, u32)> = plan
            .steps
            .iter()
            .filter_map(|s| match *s {
                Step::Write { address, value, .. } if matches!(address.index, 0x1800 | 0x1A00) => {
                    Some((address.index, address.sub, value))
                }
                _ => None,
            })
            .collect();
        assert_eq!(
            tpdo1,
            [
                (0x1800, 1, 0x8000_0181),
                (0x1800, 2, 1),
                (0x1A00, 0, 0),
                (0x1A00, 1, 0x6041_0010),
                (0x1A00, 2, 0x606C_0020),
                (0x1A00, 0, 2),
                (0x1800, 1, 0x181)
            ]
        );
    }

    #[test]
    fn an_abort_names_the_node_and_object() {
        let mut client = client();
        let mut out = VecDeque::new();
        booted(&mut client, &mut out);
        let address = ObjectAddress { index: 0x1000, sub: 0 };
        let failure = client
            .on_response(
                NodeId::from_const(3),
                SdoResponse::Abort { address, code: 0x0609_0030 },
                Duration::ZERO,
                &mut out,
            )
            .unwrap_err();
        assert_eq!(failure, ConfigurationFailure::Rejected { node: 3, index: 0x1000, sub: 0, abort_code: 0x0609_0030 });
        assert!(failure.to_string().contains("node 0x03") && failure.to_string().contains("device type"), "{failure}");
        // With the node's EDS, the object is named as the vendor's file names it.
        let names = ObjectNames::from_eds(&cmor_protocol::eds::drive_eds(Default::default()));
        assert!(failure.describe(Some(&names)).contains("(Device type)"), "{}", failure.describe(Some(&names)));
        let label = ConfigurationFailure::Rejected { node: 1, index: 0x2010, sub: 0, abort_code: abort::READ_ONLY };
        assert!(label.to_string().contains("(object)"), "no EDS: no name but the generic one");
        assert!(label.describe(Some(&names)).contains("0x2010:00 (Axis label)"), "{}", label.describe(Some(&names)));
    }

    #[test]
    fn another_drives_identity_is_refused() {
        let mut client = client();
        let mut out = VecDeque::new();
        booted(&mut client, &mut out);
        let node = NodeId::from_const(1);
        let uploaded =
            |index, sub, value| SdoResponse::Uploaded { address: ObjectAddress { index, sub }, value, len: 4 };
        client.on_response(node, uploaded(0x1000, 0, 0x0002_0192), Duration::ZERO, &mut out).unwrap();
        client.on_response(node, uploaded(0x1018, 1, 0), Duration::ZERO, &mut out).unwrap();
        let failure = client.on_response(node, uploaded(0x1018, 2, 0x0402_0030), Duration::ZERO, &mut out).unwrap_err();
        assert!(matches!(
            failure,
            ConfigurationFailure::Mismatch { check: CheckKind::Identity, found: 0x0402_0030, .. }
        ));
        assert!(failure.to_string().contains("product code"), "{failure}");
    }

    #[test]
    fn a_drive_without_0x6085_quick_stops_on_its_profile_deceleration() {
        let mut client = client();
        let plan = &mut client.plans[0];
        plan.next = plan.steps.iter().position(|s| s.address().index == objects::QUICK_STOP_DECELERATION).unwrap();
        plan.sent_at = Some(Duration::ZERO);
        let address = ObjectAddress { index: objects::QUICK_STOP_DECELERATION, sub: 0 };
        client.start_up = StartUp::Configuring;
        let mut out = VecDeque::new();
        client
            .on_response(
                NodeId::from_const(1),
                SdoResponse::Abort { address, code: abort::OBJECT_DOES_NOT_EXIST },
                Duration::ZERO,
                &mut out,
            )
            .unwrap();
        let plan = &client.plans[0];
        assert_eq!(plan.steps[plan.next], write(objects::PROFILE_DECELERATION, 0, 100_000, 4));
        assert!(plan.steps.contains(&write(objects::QUICK_STOP_OPTION_CODE, 0, 5, 2)));
    }

    #[test]
    fn a_silent_node_is_asked_again_then_times_out() {
        let mut client = client();
        let mut out = VecDeque::new();
        booted(&mut client, &mut out);
        out.clear();
        assert!(client.poll(Duration::from_millis(100), &mut out).is_ok());
        assert!(out.is_empty());
        // Two more tries (sdo_retries = 2), 100 ms apart, then the failure.
        client.poll(Duration::from_millis(101), &mut out).unwrap();
        assert_eq!(out.len(), 9, "sent again");
        client.poll(Duration::from_millis(202), &mut out).unwrap();
        assert!(matches!(
            client.poll(Duration::from_millis(303), &mut out),
            Err(ConfigurationFailure::Timeout { node: 1, index: 0x1000, .. })
        ));
    }
}
