//! The CMo-R's SubDevices: four CiA 402 wheel drives with CoE (RxPDO 0x1600: controlword and
//! target velocity; TxPDO 0x1A00: statusword, velocity, position and torque actual), four
//! magnet-force sensors, the pose source and (where the robot carries one) the yaw-rate gyro,
//! each a simple input-only SubDevice without a mailbox, as small EtherCAT terminals are. One SubDevice per force sensor rather than one
//! twelve-channel terminal: a wheel's sensor lost is then one SubDevice's WKC, as a lost node is
//! on CAN.

use std::any::Any;

use cmor_protocol::cia301::emcy::codes as emcy_codes;
use cmor_protocol::cia402::{AbortConnectionOption, Controlword, QuickStopOption, State, Statusword};
use cmor_protocol::dictionary::{Access, DefaultValue, Entry, VENDOR_ID};
use cmor_protocol::drive_dictionary::drive_objects;
use cmor_protocol::drive_profile::DriveProfile;
use cmor_protocol::sensor_dictionary::{
    FORCE_SENSOR_PRODUCT_CODE, GYRO_PRODUCT_CODE, POSE_SOURCE_PRODUCT_CODE, REVISION,
};

use crate::al::AlState;
use crate::dictionary::{CoeDictionary, CoeEntry, Writable};
use crate::emergency::Emergency;
use crate::esc::ChainPosition;
use crate::sii::{PdoEntry, PdoSpec, SiiSpec, SyncManagerSpec, SyncManagerUse};
use crate::sub_device::{Application, SubDevice};

/// CoE data type codes (ETG.1000.6 table 64).
pub mod data_type {
    /// INTEGER8.
    pub const I8: u8 = 0x02;
    /// INTEGER16.
    pub const I16: u8 = 0x03;
    /// INTEGER32.
    pub const I32: u8 = 0x04;
    /// UNSIGNED8.
    pub const U8: u8 = 0x05;
    /// UNSIGNED16.
    pub const U16: u8 = 0x06;
    /// UNSIGNED32.
    pub const U32: u8 = 0x07;
    /// VISIBLE_STRING.
    pub const STRING: u8 = 0x09;
}

/// Where a drive's mailboxes lie: MainDevice → drive at 0x1000, drive → MainDevice at 0x1080.
const DRIVE_MAILBOX_OUT: u16 = 0x1000;
const DRIVE_MAILBOX_IN: u16 = 0x1080;
/// A drive's mailbox size each way by default (the most it can have at these addresses).
pub const DRIVE_MAILBOX_BYTES: u16 = 128;
/// The smallest mailbox a drive may be given: an SDO's headers and a segment fit.
pub const MIN_DRIVE_MAILBOX_BYTES: u16 = 32;
/// Outputs (SM2) and inputs (SM3) of a drive.
pub const DRIVE_OUTPUTS: u16 = 0x1100;
/// (See [`DRIVE_OUTPUTS`].)
pub const DRIVE_INPUTS: u16 = 0x1180;
/// CiA 402 mode of operation: cyclic synchronous velocity.
const MODE_CSV: i8 = 9;

fn drive_rx_pdo() -> PdoSpec {
    PdoSpec {
        index: 0x1600,
        sync_manager: 2,
        name: "Drive outputs",
        entries: vec![
            PdoEntry { index: 0x6040, sub: 0, name: "Controlword", data_type: data_type::U16, bits: 16 },
            PdoEntry { index: 0x60FF, sub: 0, name: "Target velocity", data_type: data_type::I32, bits: 32 },
        ],
    }
}

fn drive_tx_pdo() -> PdoSpec {
    PdoSpec {
        index: 0x1A00,
        sync_manager: 3,
        name: "Drive inputs",
        entries: vec![
            PdoEntry { index: 0x6041, sub: 0, name: "Statusword", data_type: data_type::U16, bits: 16 },
            PdoEntry { index: 0x606C, sub: 0, name: "Velocity actual value", data_type: data_type::I32, bits: 32 },
            PdoEntry { index: 0x6064, sub: 0, name: "Position actual value", data_type: data_type::I32, bits: 32 },
            PdoEntry { index: 0x6077, sub: 0, name: "Torque actual value", data_type: data_type::I16, bits: 16 },
        ],
    }
}

fn mapping_objects(dictionary: &mut CoeDictionary, pdo: &PdoSpec) {
    dictionary.insert(CoeEntry::new(
        pdo.index,
        0,
        pdo.name,
        data_type::U8,
        Writable::InPreOp,
        &[pdo.entries.len() as u8],
    ));
    for (i, e) in pdo.entries.iter().enumerate() {
        let raw = u32::from(e.index) << 16 | u32::from(e.sub) << 8 | u32::from(e.bits);
        dictionary.insert(CoeEntry::new(
            pdo.index,
            i as u8 + 1,
            e.name,
            data_type::U32,
            Writable::InPreOp,
            &raw.to_le_bytes(),
        ));
    }
}

/// Objects of the CANopen drive that are CANopen's own and have no meaning on EtherCAT: the
/// heartbeat (the SyncManager watchdog stands in for it) and the PDO communication and mapping
/// parameters (0x1400–0x1BFF; EtherCAT maps by 0x1600/0x1A00 and assigns by 0x1C12/0x1C13).
fn canopen_only(index: u16) -> bool {
    matches!(index, 0x1016 | 0x1017 | 0x1400..=0x1BFF)
}

/// Power-on deceleration of the quick stop (0x6085) and the profile (0x6084), in 0.001 rad/s²:
/// 100 rad/s², the CANopen drive's; its owner may set the configured one.
pub const POWER_ON_DECELERATION_COUNTS: u32 = 100_000;

/// The bytes an entry of the CANopen dictionary starts with on the EtherCAT drive.
fn power_on_bytes(entry: &Entry, serial: u32) -> Vec<u8> {
    use cmor_protocol::cia402::objects;
    let width = usize::from(entry.data_type.bytes());
    let value = match (entry.index, entry.default) {
        (_, DefaultValue::Text(text)) => return text.as_bytes().to_vec(),
        (0x1018, _) if entry.sub == 4 => serial,
        // The drive runs cyclic synchronous velocity out of the box, as EtherCAT drives set
        // for cyclic operation do; and loses its master safely: leaving OP is a quick stop.
        (objects::MODES_OF_OPERATION, _) => MODE_CSV as u8 as u32,
        (objects::MODES_OF_OPERATION_DISPLAY, _) => MODE_CSV as u8 as u32,
        (objects::ABORT_CONNECTION_OPTION_CODE, _) => AbortConnectionOption::QuickStop.code() as u16 as u32,
        (objects::QUICK_STOP_DECELERATION | objects::PROFILE_DECELERATION, _) => POWER_ON_DECELERATION_COUNTS,
        (_, default) => default.for_node(0).unwrap_or(0),
    };
    value.to_le_bytes()[..width].to_vec()
}

/// A wheel drive's dictionary: the CANopen drive's (`cmor_protocol::drive_dictionary`, one table
/// for both buses) without its CANopen-only objects, with EtherCAT's SyncManager communication
/// types and PDO assignment and mapping (writable in PREOP).
pub fn drive_dictionary(serial: u32) -> CoeDictionary {
    let mut d = CoeDictionary::default();
    for object in drive_objects(DriveProfile::Cmor) {
        if canopen_only(object.index) {
            continue;
        }
        d.name_object(object.index, object.name);
        for entry in &object.entries {
            let writable = match entry.access {
                Access::Const | Access::Ro => Writable::Never,
                Access::Rw | Access::Rww => Writable::Always,
            };
            let data_type = entry.data_type.code() as u8;
            let mut coe =
                CoeEntry::new(entry.index, entry.sub, entry.name, data_type, writable, &power_on_bytes(entry, serial));
            coe.pdo_mappable = entry.pdo_mappable;
            d.insert(coe);
        }
    }
    d.insert(CoeEntry::new(0x1C00, 0, "Sync manager communication type", data_type::U8, Writable::Never, &[4]));
    for (sub, kind) in [(1, 1u8), (2, 2), (3, 3), (4, 4)] {
        d.insert(CoeEntry::new(0x1C00, sub, "Communication type", data_type::U8, Writable::Never, &[kind]));
    }
    let rx = drive_rx_pdo();
    let tx = drive_tx_pdo();
    mapping_objects(&mut d, &rx);
    mapping_objects(&mut d, &tx);
    d.insert(CoeEntry::new(0x1C12, 0, "RxPDO assign", data_type::U8, Writable::InPreOp, &[1]));
    d.insert(CoeEntry::new(0x1C12, 1, "RxPDO assign", data_type::U16, Writable::InPreOp, &rx.index.to_le_bytes()));
    d.insert(CoeEntry::new(0x1C13, 0, "TxPDO assign", data_type::U8, Writable::InPreOp, &[1]));
    d.insert(CoeEntry::new(0x1C13, 1, "TxPDO assign", data_type::U16, Writable::InPreOp, &tx.index.to_le_bytes()));
    d
}

/// A wheel drive's SII.
pub fn drive_sii(serial: u32) -> SiiSpec {
    drive_sii_with_mailbox(serial, DRIVE_MAILBOX_BYTES)
}

/// A wheel drive's SII with mailboxes of `mailbox_bytes` each way (clamped to what fits,
/// [`MIN_DRIVE_MAILBOX_BYTES`]..=[`DRIVE_MAILBOX_BYTES`]), as drives with small mailboxes have.
pub fn drive_sii_with_mailbox(serial: u32, mailbox_bytes: u16) -> SiiSpec {
    let facts = DriveProfile::Cmor.facts();
    let bytes = mailbox_bytes.clamp(MIN_DRIVE_MAILBOX_BYTES, DRIVE_MAILBOX_BYTES);
    let mailbox = [DRIVE_MAILBOX_OUT, bytes, DRIVE_MAILBOX_IN, bytes];
    let [out_start, out_len, in_start, in_len] = mailbox;
    let rx = drive_rx_pdo();
    let tx = drive_tx_pdo();
    SiiSpec {
        vendor: VENDOR_ID,
        product: facts.product_code,
        revision: facts.revision,
        serial,
        name: "CMo-R wheel drive",
        mailbox: Some(mailbox),
        fmmus: vec![1, 2],
        sync_managers: vec![
            SyncManagerSpec {
                start: out_start,
                len: out_len,
                control: 0x26,
                enabled: true,
                usage: SyncManagerUse::MailboxOut,
            },
            SyncManagerSpec {
                start: in_start,
                len: in_len,
                control: 0x22,
                enabled: true,
                usage: SyncManagerUse::MailboxIn,
            },
            SyncManagerSpec {
                start: DRIVE_OUTPUTS,
                len: (rx.bits() / 8) as u16,
                control: 0x64,
                enabled: true,
                usage: SyncManagerUse::Outputs,
            },
            SyncManagerSpec {
                start: DRIVE_INPUTS,
                len: (tx.bits() / 8) as u16,
                control: 0x20,
                enabled: true,
                usage: SyncManagerUse::Inputs,
            },
        ],
        tx_pdos: vec![tx],
        rx_pdos: vec![rx],
    }
}

/// A CiA 402 drive behind the PDI: the state machine follows the controlword in OP, with the
/// quick stop (0x605A, ramp on 0x6085 or 0x6084) and the reaction to losing its MainDevice
/// (leaving OP while operation is enabled: 0x6007, as the CANopen drive's to a lost
/// heartbeat); it applies the target velocity in cyclic synchronous velocity only. The actual
/// values are the ones its owner (a plant) sets.
#[derive(Debug, Clone)]
pub struct Cia402Drive {
    state: State,
    last_controlword: Controlword,
    velocity_actual: i32,
    position_actual: i32,
    torque_actual: i16,
    /// The set-point the velocity loop follows (counts, 0.001 rad/s).
    demand: i32,
    /// The set-point while ramping to standstill (quick stop, fault reaction).
    stop_demand: f64,
    /// When the ramp last advanced.
    last_ns: Option<u64>,
    /// Emergencies not yet signalled, oldest first.
    emergencies: Vec<Emergency>,
}

/// Below this |velocity| (counts, 0.001 rad/s) a stopping drive has come to rest: 0.01 rad/s, as
/// the CANopen drive's.
const STANDSTILL_COUNTS: i32 = 10;

impl Default for Cia402Drive {
    fn default() -> Self {
        Self {
            state: State::SwitchOnDisabled,
            last_controlword: Controlword(0),
            velocity_actual: 0,
            position_actual: 0,
            torque_actual: 0,
            demand: 0,
            stop_demand: 0.0,
            last_ns: None,
            emergencies: Vec::new(),
        }
    }
}

impl Cia402Drive {
    /// Its CiA 402 state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The set-point its velocity loop follows now (counts): the target velocity while
    /// operation is enabled in cyclic synchronous velocity, the ramp while stopping, else 0.
    pub fn demand(&self) -> i32 {
        self.demand
    }

    /// Sets what the drive measures (in its counts).
    pub fn set_actual(&mut self, velocity: i32, position: i32, torque: i16) {
        self.velocity_actual = velocity;
        self.position_actual = position;
        self.torque_actual = torque;
    }

    fn quick_stop_option(dictionary: &CoeDictionary) -> QuickStopOption {
        let code = dictionary.value_i32(cmor_protocol::cia402::objects::QUICK_STOP_OPTION_CODE, 0);
        QuickStopOption::from_code(code as i16).unwrap_or(QuickStopOption::RampThenDisable { quick_ramp: true })
    }

    /// Goes to `to`; a stop that starts ramps from the speed the wheel has.
    fn enter(&mut self, to: State) {
        if to.is_stopping() && !self.state.is_stopping() {
            self.stop_demand = f64::from(self.velocity_actual);
            self.last_ns = None;
        }
        self.state = to;
    }

    /// Advances a stop's ramp to `now_ns` (0x6085 for a quick stop on the quick ramp and for a
    /// fault reaction, 0x6084 otherwise) and finishes it at standstill; then the demand.
    fn run(&mut self, dictionary: &CoeDictionary, now_ns: u64) {
        use cmor_protocol::cia402::objects;
        let dt_s = self.last_ns.map_or(0.0, |last| now_ns.saturating_sub(last) as f64 * 1e-9);
        self.last_ns = Some(now_ns);
        let option = Self::quick_stop_option(dictionary);
        if self.state.is_stopping() {
            let quick = match (self.state, option) {
                (State::FaultReactionActive, _) => true,
                (_, QuickStopOption::RampThenDisable { quick_ramp } | QuickStopOption::RampThenStay { quick_ramp }) => {
                    quick_ramp
                }
                _ => true,
            };
            let index = if quick { objects::QUICK_STOP_DECELERATION } else { objects::PROFILE_DECELERATION };
            let step = f64::from(dictionary.value_u32(index, 0)) * dt_s;
            self.stop_demand -= self.stop_demand.clamp(-step, step);
            if self.stop_demand == 0.0 && self.velocity_actual.abs() < STANDSTILL_COUNTS {
                self.state = self.state.on_stop_complete(option);
            }
        }
        let csv = dictionary.value_i32(objects::MODES_OF_OPERATION, 0) == i32::from(MODE_CSV);
        self.demand = match self.state {
            State::OperationEnabled if csv => dictionary.value_i32(objects::TARGET_VELOCITY, 0),
            State::QuickStopActive | State::FaultReactionActive => self.stop_demand.round() as i32,
            _ => 0,
        };
    }
}

impl Application for Cia402Drive {
    fn update(&mut self, dictionary: &mut CoeDictionary, _state: AlState, now_ns: u64) {
        self.run(dictionary, now_ns);
        dictionary.set(0x6041, 0, &Statusword::new(self.state, 0).0.to_le_bytes());
        dictionary.set(0x606C, 0, &self.velocity_actual.to_le_bytes());
        dictionary.set(0x6064, 0, &self.position_actual.to_le_bytes());
        dictionary.set(0x6077, 0, &self.torque_actual.to_le_bytes());
        let mode = dictionary.value_u32(0x6060, 0) as u8;
        dictionary.set(0x6061, 0, &[mode]);
    }

    fn tick(&mut self, dictionary: &mut CoeDictionary, _state: AlState, now_ns: u64) {
        self.run(dictionary, now_ns);
    }

    fn outputs(&mut self, dictionary: &mut CoeDictionary, now_ns: u64) {
        let controlword = Controlword(dictionary.value_u32(0x6040, 0) as u16);
        let option = Self::quick_stop_option(dictionary);
        let to = if controlword.fault_reset() && !self.last_controlword.fault_reset() {
            self.state.on_command(cmor_protocol::cia402::Command::FaultReset, option)
        } else {
            self.state.on_command(controlword.command(), option)
        };
        if self.state == State::Fault && to != State::Fault {
            // The fault is reset: the error clears, and an emergency with code 0 says so.
            dictionary.set(cmor_protocol::cia402::objects::ERROR_CODE, 0, &0u16.to_le_bytes());
            dictionary.set(ERROR_REGISTER, 0, &[0]);
            self.emergencies.push(Emergency { error_code: emcy_codes::NO_ERROR, error_register: 0, data: [0; 5] });
        }
        self.enter(to);
        self.last_controlword = controlword;
        self.run(dictionary, now_ns);
    }

    fn state_changed(&mut self, dictionary: &mut CoeDictionary, from: AlState, to: AlState) {
        // Below OP its outputs no longer come: the MainDevice is lost, and the abort connection
        // option says what a drive with operation enabled does.
        if from != AlState::Op || to >= AlState::Op || self.state != State::OperationEnabled {
            return;
        }
        let code = dictionary.value_i32(cmor_protocol::cia402::objects::ABORT_CONNECTION_OPTION_CODE, 0);
        let option = Self::quick_stop_option(dictionary);
        let next = match AbortConnectionOption::from_code(code as i16).unwrap_or(AbortConnectionOption::QuickStop) {
            AbortConnectionOption::NoAction => self.state,
            AbortConnectionOption::Fault => {
                // The fault a lost connection is, as the CANopen drive signals a lost heartbeat.
                self.raise_fault(dictionary, emcy_codes::HEARTBEAT_LOST);
                return;
            }
            AbortConnectionOption::DisableVoltage => {
                self.state.on_command(cmor_protocol::cia402::Command::DisableVoltage, option)
            }
            AbortConnectionOption::QuickStop => {
                self.state.on_command(cmor_protocol::cia402::Command::QuickStop, option)
            }
        };
        self.enter(next);
    }

    fn can_raise_faults(&self) -> bool {
        true
    }

    fn raise_fault(&mut self, dictionary: &mut CoeDictionary, error_code: u16) -> bool {
        if !matches!(self.state, State::Fault | State::FaultReactionActive) {
            self.enter(self.state.on_fault());
            // Error register: generic error, as the CANopen drive's.
            dictionary.set(cmor_protocol::cia402::objects::ERROR_CODE, 0, &error_code.to_le_bytes());
            dictionary.set(ERROR_REGISTER, 0, &[0x01]);
            self.emergencies.push(Emergency { error_code, error_register: 0x01, data: [0; 5] });
        }
        true
    }

    fn take_emergency(&mut self) -> Option<Emergency> {
        (!self.emergencies.is_empty()).then(|| self.emergencies.remove(0))
    }
}

/// The error register (CiA 301 0x1001).
const ERROR_REGISTER: u16 = 0x1001;

/// An input-only SubDevice (a sensor terminal): the inputs its owner sets.
#[derive(Debug, Clone, Default)]
pub struct SensorInputs {
    /// The TxPDO's bytes.
    pub bytes: Vec<u8>,
    /// The objects they are, in order, with their lengths.
    layout: Vec<(u16, u8, usize)>,
}

impl Application for SensorInputs {
    fn update(&mut self, dictionary: &mut CoeDictionary, _state: AlState, _now_ns: u64) {
        let mut at = 0;
        for (index, sub, n) in &self.layout {
            if let Some(bytes) = self.bytes.get(at..at + n) {
                dictionary.set(*index, *sub, bytes);
            }
            at += n;
        }
    }
}

fn sensor(
    name: &'static str,
    product: u32,
    serial: u32,
    entries: Vec<PdoEntry>,
) -> (SiiSpec, CoeDictionary, SensorInputs) {
    let tx = PdoSpec { index: 0x1A00, sync_manager: 0, name, entries };
    let bytes = (tx.bits() / 8) as u16;
    let mut dictionary = CoeDictionary::default();
    let mut layout = Vec::new();
    for e in &tx.entries {
        let n = usize::from(e.bits) / 8;
        dictionary.insert(CoeEntry::new(e.index, e.sub, e.name, e.data_type, Writable::Never, &vec![0; n]));
        layout.push((e.index, e.sub, n));
    }
    let sii = SiiSpec {
        vendor: VENDOR_ID,
        product,
        revision: REVISION,
        serial,
        name,
        mailbox: None,
        fmmus: vec![2],
        sync_managers: vec![SyncManagerSpec {
            start: 0x1000,
            len: bytes,
            control: 0x00,
            enabled: true,
            usage: SyncManagerUse::Inputs,
        }],
        tx_pdos: vec![tx],
        rx_pdos: vec![],
    };
    (sii, dictionary, SensorInputs { bytes: vec![0; usize::from(bytes)], layout })
}

/// A wheel's magnet-force sensor: three group forces in 0.1 N (i16).
pub fn force_sensor(serial: u32) -> (SiiSpec, CoeDictionary, SensorInputs) {
    let force = |sub, name| PdoEntry { index: 0x2100, sub, name, data_type: data_type::I16, bits: 16 };
    sensor(
        "CMo-R magnet force sensor",
        FORCE_SENSOR_PRODUCT_CODE,
        serial,
        vec![force(1, "Force group 1"), force(2, "Force group 2"), force(3, "Force group 3")],
    )
}

/// The pose source: x, y in µm (i32), heading in µrad (i32), the fix's age in 0.1 ms (u16),
/// its sequence (u16).
pub fn pose_source(serial: u32) -> (SiiSpec, CoeDictionary, SensorInputs) {
    let e = |index, name, data_type, bits| PdoEntry { index, sub: 0, name, data_type, bits };
    sensor(
        "CMo-R pose source",
        POSE_SOURCE_PRODUCT_CODE,
        serial,
        vec![
            e(0x2200, "Pose x", data_type::I32, 32),
            e(0x2201, "Pose y", data_type::I32, 32),
            e(0x2202, "Pose heading", data_type::I32, 32),
            e(0x2203, "Fix age", data_type::U16, 16),
            e(0x2204, "Fix sequence", data_type::U16, 16),
        ],
    )
}

/// The yaw-rate gyro: the mean yaw rate since the last sample in µrad/s (i32) and the
/// integrated yaw angle in µrad (i32, wrapping), the CANopen gyro's TPDO1.
pub fn gyro(serial: u32) -> (SiiSpec, CoeDictionary, SensorInputs) {
    let e = |index, name| PdoEntry { index, sub: 0, name, data_type: data_type::I32, bits: 32 };
    sensor("CMo-R yaw-rate gyro", GYRO_PRODUCT_CODE, serial, vec![e(0x2300, "Yaw rate"), e(0x2301, "Yaw angle")])
}

/// SubDevices on the robot's segment without a gyro.
pub const ROBOT_SUB_DEVICES: usize = 9;
/// The gyro's chain position, where the robot has one: after the pose source, the last.
pub const GYRO_POSITION: usize = ROBOT_SUB_DEVICES;

/// The robot's segment in chain order: the four drives (FL, FR, RR, RL), the four force
/// sensors, the pose source ([`ROBOT_SUB_DEVICES`] of them).
pub fn robot_sub_devices() -> Vec<SubDevice> {
    robot_sub_devices_with(DRIVE_MAILBOX_BYTES, false)
}

/// [`robot_sub_devices`] with the drives' mailboxes `drive_mailbox_bytes` each way, and with
/// the gyro at [`GYRO_POSITION`] where `with_gyro`.
pub fn robot_sub_devices_with(drive_mailbox_bytes: u16, with_gyro: bool) -> Vec<SubDevice> {
    let mut devices = Vec::new();
    for i in 0..4u32 {
        devices.push((
            drive_sii_with_mailbox(i + 1, drive_mailbox_bytes),
            drive_dictionary(i + 1),
            Box::new(Cia402Drive::default()) as Box<dyn Application>,
        ));
    }
    for i in 0..4u32 {
        let (sii, dictionary, app) = force_sensor(i + 1);
        devices.push((sii, dictionary, Box::new(app)));
    }
    let (sii, dictionary, app) = pose_source(1);
    devices.push((sii, dictionary, Box::new(app)));
    if with_gyro {
        let (sii, dictionary, app) = gyro(1);
        devices.push((sii, dictionary, Box::new(app)));
    }
    let last = devices.len() - 1;
    devices
        .into_iter()
        .enumerate()
        .map(|(i, (sii, dictionary, app))| {
            let position = if i == last { ChainPosition::Last } else { ChainPosition::Middle };
            SubDevice::new(sii, dictionary, app, position)
        })
        .collect()
}

/// Downcasts an application to what it is.
pub fn application_as<T: 'static>(application: &mut dyn Application) -> Option<&mut T> {
    (application as &mut dyn Any).downcast_mut::<T>()
}

#[cfg(test)]
mod tests {
    use super::*;
    use cmor_protocol::cia402::objects;

    /// A drive enabled in OP at `speed` counts, its wheel turning at that speed.
    fn enabled_at(speed: i32) -> (Cia402Drive, CoeDictionary) {
        let mut dictionary = drive_dictionary(1);
        let mut drive = Cia402Drive::default();
        dictionary.set(objects::TARGET_VELOCITY, 0, &speed.to_le_bytes());
        for (k, controlword) in [0x0006u16, 0x0007, 0x000F].into_iter().enumerate() {
            dictionary.set(objects::CONTROLWORD, 0, &controlword.to_le_bytes());
            drive.outputs(&mut dictionary, k as u64 * 1_000_000);
        }
        drive.set_actual(speed, 0, 0);
        assert_eq!((drive.state(), drive.demand()), (State::OperationEnabled, speed));
        (drive, dictionary)
    }

    /// Runs the drive for `ms` milliseconds from `from_ms`, its wheel following its demand.
    fn run(drive: &mut Cia402Drive, dictionary: &mut CoeDictionary, from_ms: u64, ms: u64) {
        for t in from_ms..from_ms + ms {
            drive.tick(dictionary, AlState::Op, t * 1_000_000);
            drive.set_actual(drive.demand(), 0, 0);
        }
    }

    #[test]
    fn a_quick_stop_ramps_on_the_quick_stop_deceleration_then_disables() {
        let (mut drive, mut dictionary) = enabled_at(5_000);
        // 100 rad/s² (100 000 counts/s²): 5 rad/s takes 50 ms.
        dictionary.set(objects::CONTROLWORD, 0, &0x0002u16.to_le_bytes());
        drive.outputs(&mut dictionary, 10_000_000);
        assert_eq!(drive.state(), State::QuickStopActive);
        run(&mut drive, &mut dictionary, 10, 25);
        assert!((2_400..=2_600).contains(&drive.demand()), "half-way: {}", drive.demand());
        run(&mut drive, &mut dictionary, 35, 30);
        assert_eq!((drive.demand(), drive.state()), (0, State::SwitchOnDisabled));
    }

    #[test]
    fn losing_the_main_device_with_operation_enabled_is_a_quick_stop_unless_told_otherwise() {
        let (mut drive, mut dictionary) = enabled_at(5_000);
        drive.state_changed(&mut dictionary, AlState::Op, AlState::SafeOp);
        assert_eq!(drive.state(), State::QuickStopActive);
        run(&mut drive, &mut dictionary, 10, 100);
        assert_eq!((drive.demand(), drive.state()), (0, State::SwitchOnDisabled));
        // 0x6007 = 1: the fault reaction, then fault.
        let (mut drive, mut dictionary) = enabled_at(5_000);
        dictionary.set(objects::ABORT_CONNECTION_OPTION_CODE, 0, &1i16.to_le_bytes());
        drive.state_changed(&mut dictionary, AlState::Op, AlState::SafeOp);
        run(&mut drive, &mut dictionary, 10, 100);
        assert_eq!((drive.demand(), drive.state()), (0, State::Fault));
        // 0x6007 = 0: no action, the last set-point holds.
        let (mut drive, mut dictionary) = enabled_at(5_000);
        dictionary.set(objects::ABORT_CONNECTION_OPTION_CODE, 0, &0i16.to_le_bytes());
        drive.state_changed(&mut dictionary, AlState::Op, AlState::SafeOp);
        run(&mut drive, &mut dictionary, 10, 100);
        assert_eq!((drive.demand(), drive.state()), (5_000, State::OperationEnabled));
    }

    #[test]
    fn the_target_velocity_applies_in_cyclic_synchronous_velocity_only() {
        let (mut drive, mut dictionary) = enabled_at(5_000);
        dictionary.set(objects::MODES_OF_OPERATION, 0, &[3]);
        run(&mut drive, &mut dictionary, 10, 1);
        assert_eq!(drive.demand(), 0);
    }

    #[test]
    fn the_drive_dictionary_is_the_canopen_drive_s_without_canopen_s_own_objects() {
        let dictionary = drive_dictionary(7);
        let canopen: Vec<u16> = drive_objects(DriveProfile::Cmor).iter().map(|o| o.index).collect();
        for index in dictionary.objects().keys() {
            assert!(
                canopen.contains(index) || matches!(index, 0x1600 | 0x1A00 | 0x1C00 | 0x1C12 | 0x1C13),
                "{index:#x}"
            );
        }
        for index in canopen.iter().filter(|i| !canopen_only(**i)) {
            assert!(dictionary.objects().contains_key(index), "{index:#x} missing");
        }
        assert_eq!(dictionary.value_u32(0x1018, 4), 7, "serial number");
        assert_eq!(dictionary.object_name(0x1018), "Identity object");
        assert!(dictionary.entry(0x1800, 1).is_err() && dictionary.entry(0x1017, 0).is_err());
    }
}
