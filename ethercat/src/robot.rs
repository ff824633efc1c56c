//! The CMo-R's SubDevices: four CiA 402 wheel drives with CoE (RxPDO 0x1600: controlword and
//! target velocity; TxPDO 0x1A00: statusword, velocity, position and torque actual), four
//! magnet-force sensors and the pose source, each a simple input-only SubDevice without a
//! mailbox, as small EtherCAT terminals are. One SubDevice per force sensor rather than one
//! twelve-channel terminal: a wheel's sensor lost is then one SubDevice's WKC, as a lost node is
//! on CAN.

use std::any::Any;

use cmor_protocol::cia402::{Controlword, QuickStopOption, State, Statusword};
use cmor_protocol::dictionary::VENDOR_ID;
use cmor_protocol::drive_dictionary::DEVICE_TYPE;
use cmor_protocol::drive_profile::DriveProfile;
use cmor_protocol::sensor_dictionary::{FORCE_SENSOR_PRODUCT_CODE, POSE_SOURCE_PRODUCT_CODE, REVISION};

use crate::al::AlState;
use crate::dictionary::{CoeDictionary, CoeEntry, Writable};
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

fn identity(
    dictionary: &mut CoeDictionary,
    device_type: u32,
    name: &'static str,
    product: u32,
    revision: u32,
    serial: u32,
) {
    dictionary.insert(CoeEntry::new(
        0x1000,
        0,
        "Device type",
        data_type::U32,
        Writable::Never,
        &device_type.to_le_bytes(),
    ));
    dictionary.insert(CoeEntry::new(
        0x1008,
        0,
        "Manufacturer device name",
        data_type::STRING,
        Writable::Never,
        name.as_bytes(),
    ));
    dictionary.insert(CoeEntry::new(0x1018, 0, "Identity object", data_type::U8, Writable::Never, &[4]));
    for (sub, value) in [(1, VENDOR_ID), (2, product), (3, revision), (4, serial)] {
        dictionary.insert(CoeEntry::new(
            0x1018,
            sub,
            "Identity",
            data_type::U32,
            Writable::Never,
            &value.to_le_bytes(),
        ));
    }
}

/// A wheel drive's dictionary: identity, SM communication types, PDO assignment and mapping
/// (writable in PREOP), the CiA 402 objects.
pub fn drive_dictionary(serial: u32) -> CoeDictionary {
    let facts = DriveProfile::Cmor.facts();
    let mut d = CoeDictionary::default();
    identity(&mut d, DEVICE_TYPE, "CMo-R wheel drive", facts.product_code, facts.revision, serial);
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
    d.insert(CoeEntry::new(0x6040, 0, "Controlword", data_type::U16, Writable::Always, &[0, 0]));
    d.insert(CoeEntry::new(0x6041, 0, "Statusword", data_type::U16, Writable::Never, &[0, 0]));
    d.insert(CoeEntry::new(0x6060, 0, "Modes of operation", data_type::I8, Writable::Always, &[MODE_CSV as u8]));
    d.insert(CoeEntry::new(0x6061, 0, "Modes of operation display", data_type::I8, Writable::Never, &[MODE_CSV as u8]));
    d.insert(CoeEntry::new(0x6064, 0, "Position actual value", data_type::I32, Writable::Never, &[0; 4]));
    d.insert(CoeEntry::new(0x606C, 0, "Velocity actual value", data_type::I32, Writable::Never, &[0; 4]));
    d.insert(CoeEntry::new(0x6077, 0, "Torque actual value", data_type::I16, Writable::Never, &[0; 2]));
    d.insert(CoeEntry::new(0x60FF, 0, "Target velocity", data_type::I32, Writable::Always, &[0; 4]));
    // Supported drive modes: bit 8 = cyclic synchronous velocity.
    d.insert(CoeEntry::new(
        0x6502,
        0,
        "Supported drive modes",
        data_type::U32,
        Writable::Never,
        &(1u32 << 8).to_le_bytes(),
    ));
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

/// A CiA 402 drive behind the PDI: the state machine follows the controlword in OP; the
/// actual values are the ones its owner (a plant) sets.
#[derive(Debug, Clone)]
pub struct Cia402Drive {
    state: State,
    last_controlword: Controlword,
    velocity_actual: i32,
    position_actual: i32,
    torque_actual: i16,
}

impl Default for Cia402Drive {
    fn default() -> Self {
        Self {
            state: State::SwitchOnDisabled,
            last_controlword: Controlword(0),
            velocity_actual: 0,
            position_actual: 0,
            torque_actual: 0,
        }
    }
}

impl Cia402Drive {
    /// Its CiA 402 state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Sets what the drive measures (in its counts).
    pub fn set_actual(&mut self, velocity: i32, position: i32, torque: i16) {
        self.velocity_actual = velocity;
        self.position_actual = position;
        self.torque_actual = torque;
    }
}

impl Application for Cia402Drive {
    fn update(&mut self, dictionary: &mut CoeDictionary, _state: AlState, _now_ns: u64) {
        dictionary.set(0x6041, 0, &Statusword::new(self.state, 0).0.to_le_bytes());
        dictionary.set(0x606C, 0, &self.velocity_actual.to_le_bytes());
        dictionary.set(0x6064, 0, &self.position_actual.to_le_bytes());
        dictionary.set(0x6077, 0, &self.torque_actual.to_le_bytes());
        let mode = dictionary.value_u32(0x6060, 0) as u8;
        dictionary.set(0x6061, 0, &[mode]);
    }

    fn outputs(&mut self, dictionary: &mut CoeDictionary, _now_ns: u64) {
        let controlword = Controlword(dictionary.value_u32(0x6040, 0) as u16);
        if controlword.fault_reset() && !self.last_controlword.fault_reset() {
            self.state =
                self.state.on_command(cmor_protocol::cia402::Command::FaultReset, QuickStopOption::DisableDrive);
        } else {
            self.state = self.state.on_command(controlword.command(), QuickStopOption::DisableDrive);
        }
        self.last_controlword = controlword;
    }

    fn state_changed(&mut self, _dictionary: &mut CoeDictionary, from: AlState, to: AlState) {
        // Outputs are no longer valid below OP: the drive function is disabled.
        if from == AlState::Op && to < AlState::Op {
            self.state = State::SwitchOnDisabled;
        }
    }
}

impl Cia402Drive {
    /// The set-point the drive applies: the target velocity while operation is enabled.
    pub fn demand(dictionary: &CoeDictionary, state: State) -> i32 {
        if state == State::OperationEnabled { dictionary.value_u32(0x60FF, 0) as i32 } else { 0 }
    }
}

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

/// SubDevices on the robot's segment.
pub const ROBOT_SUB_DEVICES: usize = 9;

/// The robot's segment in chain order: the four drives (FL, FR, RR, RL), the four force
/// sensors, the pose source ([`ROBOT_SUB_DEVICES`] of them).
pub fn robot_sub_devices() -> Vec<SubDevice> {
    robot_sub_devices_with(DRIVE_MAILBOX_BYTES)
}

/// [`robot_sub_devices`] with the drives' mailboxes `drive_mailbox_bytes` each way.
pub fn robot_sub_devices_with(drive_mailbox_bytes: u16) -> Vec<SubDevice> {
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
