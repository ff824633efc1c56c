//! One emulated CiA 402 wheel drive in cyclic synchronous velocity mode: the NMT slave, the
//! power drive state machine, the SDO server for its configuration objects, the heartbeat
//! producer (0x1017) and consumer (0x1016), and its PDOs.
//!
//! Its drive profile ([`DriveProfile`]) decides its units, its power-on PDOs and which optional
//! objects it has. The PDO parameters are writable in pre-operational with CiA 301's rules
//! and the drive uses what was written: with a synchronous RPDO1 (types 0–240) the target
//! received during a cycle is applied at the next SYNC, and synchronous TPDOs are sampled at
//! SYNC; event-driven ones (254/255) go on a change or their event timer. The controlword acts
//! on reception, as drives process it.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::emcy::{EmcyFrame, codes};
use cmor_protocol::cia301::heartbeat::{
    CONSUMER_TIME_INDEX, ConsumerEntry, HeartbeatFrame, HeartbeatMonitor, PRODUCER_TIME_INDEX,
};
use cmor_protocol::cia301::nmt::{NmtCommand, NmtState};
use cmor_protocol::cia301::pdo_parameters::MappingEntry;
use cmor_protocol::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse, abort};
use cmor_protocol::cia301::sdo_server::{SdoServer, SdoTransfer};
use cmor_protocol::cia402::{
    AbortConnectionOption, Command, Controlword, ModeOfOperation, QuickStopOption, State, Statusword, objects,
};
use cmor_protocol::counts::to_counts;
use cmor_protocol::dictionary::{Access, DefaultValue, Object, find};
use cmor_protocol::drive_dictionary::drive_objects;
use cmor_protocol::drive_profile::DriveProfile;
use cmor_protocol::units::DriveUnits;
use cmor_protocol::{DecodeError, Frame};

use crate::drive_pdos::{DrivePdos, PdoObject};
use crate::injection::WheelFaults;
use crate::plant_model::WheelReading;

/// |velocity| below which a stopping drive counts as stopped.
const STANDSTILL_RAD_S: f64 = 0.01;
/// |actual − target| within which statusword bit 10 (target reached) is set.
const TARGET_WINDOW_RAD_S: f64 = 0.05;

/// The longest text a writable text entry (the axis label) takes.
const MAX_TEXT_BYTES: usize = 64;

/// The motor's top speed at the wheel: no set-point drives the wheel faster (a real drive
/// limits its target velocity to its motor's maximum speed, 0x6080). The CMo-R's wheels are
/// commanded below 30 rad/s; a rogue RPDO asking 2·10⁶ rad/s made the physical plant
/// non-finite, so that the robot's true speed read 2147 m/s for ever after.
pub(crate) const MAX_WHEEL_SPEED_RAD_S: f64 = 100.0;

/// Emulated drive settings that are not configured over the bus.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveSettings {
    /// Power-on value of 0x6085 (the quick-stop deceleration) and 0x6084 (the profile
    /// deceleration), at the wheel.
    pub quick_stop_decel_rad_s2: f64,
    /// Behind the kinematic plant (which has no torque), the wheel acceleration reported as
    /// 100 % rated torque.
    pub rated_accel_rad_s2: f64,
}

impl Default for DriveSettings {
    fn default() -> Self {
        Self { quick_stop_decel_rad_s2: 100.0, rated_accel_rad_s2: 50.0 }
    }
}

/// One emulated CiA 402 drive: NMT and the CiA 402 state machine, its object dictionary by
/// SDO, heartbeat producer and consumer, and its PDOs.
#[derive(Debug, Clone)]
pub struct EmulatedDrive {
    node: NodeId,
    profile: DriveProfile,
    units: DriveUnits,
    /// The profile's dictionary, for what is not served from the drive's state.
    dictionary: Vec<Object>,
    pdos: DrivePdos,
    /// 0x605B–0x605E: shutdown, disable operation, halt, fault reaction option codes.
    option_codes: [i16; 4],
    /// 0x6084, the ramp of quick-stop options 1 and 5.
    profile_decel_rad_s2: f64,
    sdo: SdoTransfer,
    /// Texts written by SDO (0x2010, the axis label), over the dictionary's.
    texts: std::collections::BTreeMap<ObjectAddress, Vec<u8>>,
    nmt: NmtState,
    state: State,
    last_controlword: Controlword,
    mode: ModeOfOperation,
    quick_stop: QuickStopOption,
    quick_stop_decel_rad_s2: f64,
    /// 0x6007: what a lost master (heartbeat expired, NMT out of operational) does here.
    abort_connection: AbortConnectionOption,
    settings: DriveSettings,
    latched_target_rad_s: f64,
    applied_target_rad_s: f64,
    /// The demand while ramping to standstill (quick stop or fault reaction).
    stop_demand_rad_s: f64,
    producer_time_ms: u16,
    next_heartbeat: Duration,
    consumer: Option<HeartbeatMonitor>,
    error_code: u16,
    boot_sent: bool,
    /// The last SYNC's reading, for the actual-value objects served by SDO and PDO.
    last_reading: Option<WheelReading>,
    /// The wheel speed at the latest tick or SYNC.
    live_speed_rad_s: f64,
    // Injected faults (the scenario's timeline).
    heartbeat_muted: bool,
    refuses_enable: bool,
    /// The angle the encoder stuck at.
    stuck_angle_rad: Option<f64>,
}

impl EmulatedDrive {
    /// A drive of `profile` at node `node`, powered on (NMT initialising, switch-on disabled).
    pub fn new(node: NodeId, profile: DriveProfile, settings: DriveSettings) -> Self {
        let units = profile.facts().units.drive_units().expect("every profile's units are checked by its tests");
        Self {
            node,
            profile,
            units,
            dictionary: drive_objects(profile),
            pdos: DrivePdos::power_on(profile, node),
            option_codes: [0, 1, 1, 2],
            profile_decel_rad_s2: settings.quick_stop_decel_rad_s2,
            sdo: SdoTransfer::default(),
            texts: std::collections::BTreeMap::new(),
            nmt: NmtState::Initialising,
            state: State::NotReadyToSwitchOn,
            last_controlword: Controlword::default(),
            mode: ModeOfOperation::Other(0),
            quick_stop: QuickStopOption::RampThenDisable { quick_ramp: true },
            quick_stop_decel_rad_s2: settings.quick_stop_decel_rad_s2,
            abort_connection: AbortConnectionOption::default(),
            settings,
            latched_target_rad_s: 0.0,
            applied_target_rad_s: 0.0,
            stop_demand_rad_s: 0.0,
            producer_time_ms: 0,
            next_heartbeat: Duration::ZERO,
            consumer: None,
            error_code: codes::NO_ERROR,
            boot_sent: false,
            last_reading: None,
            live_speed_rad_s: 0.0,
            heartbeat_muted: false,
            refuses_enable: false,
            stuck_angle_rad: None,
        }
    }

    /// Its CiA 402 state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Its node id.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// Its drive profile.
    pub fn profile(&self) -> DriveProfile {
        self.profile
    }

    /// Its NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }

    /// The wheel speed the drive's velocity loop is asked for now.
    pub fn demand_rad_s(&self) -> f64 {
        let demand = match self.state {
            State::OperationEnabled if self.mode == ModeOfOperation::CyclicSynchronousVelocity => {
                self.applied_target_rad_s
            }
            State::QuickStopActive | State::FaultReactionActive => self.stop_demand_rad_s,
            _ => 0.0,
        };
        demand.clamp(-MAX_WHEEL_SPEED_RAD_S, MAX_WHEEL_SPEED_RAD_S)
    }

    /// Power-on and time-driven behaviour: boot-up, heartbeats, consumer expiry, stop ramps.
    pub fn tick(&mut self, now: Duration, dt_s: f64, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        if !self.boot_sent {
            out.push_back(HeartbeatFrame { node: self.node, state: NmtState::Initialising }.encode());
            self.boot_sent = true;
            self.nmt = NmtState::PreOperational;
            self.state = State::SwitchOnDisabled; // transition 1 after self-test
        }
        if self.producer_time_ms > 0 && now >= self.next_heartbeat && !self.heartbeat_muted {
            out.push_back(HeartbeatFrame { node: self.node, state: self.nmt }.encode());
            self.next_heartbeat = now + Duration::from_millis(u64::from(self.producer_time_ms));
        }
        if let Some(consumer) = self.consumer.as_mut()
            && consumer.poll_expiry(now)
        {
            self.connection_lost(actual_rad_s, out);
        }
        if self.state.is_stopping() {
            let step = self.stop_decel_rad_s2() * dt_s;
            self.stop_demand_rad_s -= self.stop_demand_rad_s.clamp(-step, step);
            if self.stop_demand_rad_s == 0.0 && actual_rad_s.abs() < STANDSTILL_RAD_S {
                self.state = self.state.on_stop_complete(self.quick_stop);
            }
        }
        self.live_speed_rad_s = actual_rad_s;
        if self.nmt.pdo_allowed() {
            for i in 0..2 {
                if !self.pdos.is_event_driven(i) {
                    continue;
                }
                let frame = self.tpdo_frame(i);
                if self.pdos.due_on_event(i, now, &frame) {
                    out.push_back(frame);
                }
            }
        }
    }

    /// The ramp of the stop under way: quick-stop options 2 and 6 ramp on 0x6085, the others
    /// (and a fault reaction) on 0x6084.
    fn stop_decel_rad_s2(&self) -> f64 {
        match self.quick_stop {
            QuickStopOption::RampThenDisable { quick_ramp: true }
            | QuickStopOption::RampThenStay { quick_ramp: true }
                if self.state == State::QuickStopActive =>
            {
                self.quick_stop_decel_rad_s2
            }
            _ if self.state == State::FaultReactionActive && self.profile.facts().has_quick_stop_deceleration => {
                self.quick_stop_decel_rad_s2
            }
            _ => self.profile_decel_rad_s2,
        }
    }

    /// TPDO `i` with the drive's values now.
    fn tpdo_frame(&self, i: usize) -> Frame {
        self.pdos.tpdo(i).pack(|address| self.mapped_value(address))
    }

    /// The raw value of a mappable object, as a TPDO carries it. The process values a TPDO
    /// maps every cycle are read here directly (a benchmark: through the SDO server's `read` the
    /// lockstep cycle cost ~500 instructions more); the rest as SDO reads them.
    #[inline]
    fn mapped_value(&self, address: ObjectAddress) -> u32 {
        let reading =
            self.last_reading.unwrap_or(WheelReading { speed_rad_s: 0.0, angle_rad: 0.0, torque_permille: 0.0 });
        match (address.index, address.sub) {
            (objects::STATUSWORD, 0) => u32::from(self.statusword().0),
            (objects::VELOCITY_ACTUAL, 0) => self.units.velocity_counts(reading.speed_rad_s) as u32,
            (objects::POSITION_ACTUAL, 0) => self.units.position_counts(reading.angle_rad) as u32,
            (objects::TORQUE_ACTUAL, 0) => {
                u32::from(
                    to_counts(reading.torque_permille, 1.0, i64::from(i16::MIN), i64::from(i16::MAX)) as i16 as u16
                )
            }
            _ => self.read(address).map_or(0, |(value, _)| value),
        }
    }

    /// The injected faults now active on this drive; `angle_rad` is the encoder's reading now.
    pub fn set_faults(&mut self, faults: &WheelFaults, angle_rad: f64) {
        self.heartbeat_muted = faults.drive_heartbeat_muted;
        self.refuses_enable = faults.drive_refuses_enable;
        self.stuck_angle_rad =
            if faults.encoder_stuck { Some(self.stuck_angle_rad.unwrap_or(angle_rad)) } else { None };
    }

    /// A fault inside the drive (transition 13) with its EMCY.
    pub fn raise_fault(&mut self, error_code: u16, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        if self.state == State::Fault || self.state == State::FaultReactionActive {
            return;
        }
        self.state = self.state.on_fault();
        self.stop_demand_rad_s = actual_rad_s;
        self.error_code = error_code;
        out.push_back(EmcyFrame { node: self.node, error_code, error_register: 0x01, manufacturer: [0; 5] }.encode());
    }

    /// The master is gone (its heartbeat expired): EMCY 0x8130, then the abort connection
    /// option (0x6007).
    fn connection_lost(&mut self, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        if self.abort_connection == AbortConnectionOption::Fault {
            self.raise_fault(codes::HEARTBEAT_LOST, actual_rad_s, out);
            return;
        }
        // Error register: generic (bit 0) and communication (bit 4).
        out.push_back(
            EmcyFrame {
                node: self.node,
                error_code: codes::HEARTBEAT_LOST,
                error_register: 0x11,
                manufacturer: [0; 5],
            }
            .encode(),
        );
        self.abort_connection_action(actual_rad_s, out);
    }

    /// What 0x6007 asks for when the connection to the master is lost.
    fn abort_connection_action(&mut self, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        match self.abort_connection {
            AbortConnectionOption::NoAction => {}
            AbortConnectionOption::Fault => self.raise_fault(codes::HEARTBEAT_LOST, actual_rad_s, out),
            AbortConnectionOption::DisableVoltage => {
                self.state = self.state.on_command(Command::DisableVoltage, self.quick_stop);
            }
            AbortConnectionOption::QuickStop => self.enter_quick_stop(actual_rad_s),
        }
    }

    fn enter_quick_stop(&mut self, actual_rad_s: f64) {
        let before = self.state;
        self.state = before.on_command(Command::QuickStop, self.quick_stop);
        if self.state == State::QuickStopActive && before != State::QuickStopActive {
            self.stop_demand_rad_s = actual_rad_s;
        }
    }

    /// An NMT command. Leaving operational (stopped, pre-operational, reset) cuts the drive
    /// off its RPDOs, so it counts as a lost connection: the abort connection option acts.
    pub fn on_nmt(&mut self, command: NmtCommand, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        let before = self.nmt;
        self.nmt = self.nmt.after(command);
        if before == NmtState::Operational && self.nmt != NmtState::Operational {
            self.abort_connection_action(actual_rad_s, out);
        }
        match command {
            NmtCommand::ResetNode => {
                // The application's parameters (0x6000–0x9FFF) return to their power-on values.
                self.mode = ModeOfOperation::Other(0);
                self.quick_stop = QuickStopOption::RampThenDisable { quick_ramp: true };
                self.quick_stop_decel_rad_s2 = self.settings.quick_stop_decel_rad_s2;
                self.profile_decel_rad_s2 = self.settings.quick_stop_decel_rad_s2;
                self.abort_connection = AbortConnectionOption::default();
                self.option_codes = [0, 1, 1, 2];
            }
            NmtCommand::ResetCommunication
            | NmtCommand::StartRemoteNode
            | NmtCommand::StopRemoteNode
            | NmtCommand::EnterPreOperational => {}
        }
        if self.nmt == NmtState::Initialising {
            // Reset: the communication parameters (0x1000–0x1FFF) return to their power-on
            // values and boot-up is announced again on the next tick.
            self.boot_sent = false;
            self.consumer = None;
            self.producer_time_ms = 0;
            self.pdos = DrivePdos::power_on(self.profile, self.node);
            self.sdo = SdoTransfer::default();
        }
    }

    /// A heartbeat on the bus, for its consumer (it watches the controller's).
    pub fn on_heartbeat(&mut self, heartbeat: HeartbeatFrame, now: Duration) {
        if let Some(consumer) = self.consumer.as_mut() {
            consumer.record(heartbeat, now);
        }
    }

    /// Whether `frame` is this drive's RPDO1 (by its configured COB-ID).
    #[inline]
    pub fn is_rpdo(&self, frame: &Frame) -> bool {
        let rpdo = self.pdos.rpdo();
        rpdo.is_active() && frame.id() == cmor_protocol::CanId::Standard(rpdo.can_id())
    }

    /// RPDO1 as mapped: the controlword acts now; the target waits for SYNC (synchronous
    /// transmission types) or applies at once (254/255). A PDO shorter than its mapping is not
    /// processed (CiA 301 §7.2.2.2): that is the error.
    pub fn on_rpdo(&mut self, frame: &Frame, actual_rad_s: f64, out: &mut VecDeque<Frame>) -> Result<(), DecodeError> {
        if !self.nmt.pdo_allowed() {
            return Ok(());
        }
        let rpdo = self.pdos.rpdo();
        let Some(values) = rpdo.unpack(frame) else {
            let (expected, got) = (rpdo.len_bytes(), frame.data().len());
            return Err(DecodeError::Length { id: frame.id(), what: "drive RPDO1 (as mapped)", expected, got });
        };
        let mut controlword = None;
        let mut target_counts = None;
        for (address, value, _) in values {
            match (address.index, address.sub) {
                (objects::CONTROLWORD, 0) => controlword = Some(Controlword(value as u16)),
                (objects::TARGET_VELOCITY, 0) => target_counts = Some(value as i32),
                _ => {}
            }
        }
        if let Some(word) = controlword {
            self.apply_controlword(word, actual_rad_s, out);
        }
        if let Some(counts) = target_counts {
            self.latched_target_rad_s = self.units.velocity_rad_s(i64::from(counts));
            if !self.pdos.rpdo_is_synchronous() && self.state == State::OperationEnabled {
                self.applied_target_rad_s = self.latched_target_rad_s;
            }
        }
        Ok(())
    }

    /// A controlword, from RPDO1 or written by SDO (0x6040: also in pre-operational).
    fn apply_controlword(&mut self, word: Controlword, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        let rising_fault_reset = word.fault_reset() && !self.last_controlword.fault_reset();
        self.last_controlword = word;
        let before = self.state;
        let decoded = if rising_fault_reset { Command::FaultReset } else { word.command() };
        if decoded == Command::FaultReset && before != State::Fault {
            return;
        }
        self.state = before.on_command(decoded, self.quick_stop);
        if self.refuses_enable && self.state == State::OperationEnabled && before != State::OperationEnabled {
            self.state = before;
        }
        if self.state == State::QuickStopActive && before != State::QuickStopActive {
            self.stop_demand_rad_s = actual_rad_s;
        }
        if before == State::Fault && self.state != State::Fault {
            self.error_code = codes::NO_ERROR;
            out.push_back(
                EmcyFrame { node: self.node, error_code: codes::NO_ERROR, error_register: 0, manufacturer: [0; 5] }
                    .encode(),
            );
        }
        if self.state == State::OperationEnabled && before != State::OperationEnabled {
            // Enabling must not jump to a stale target.
            self.applied_target_rad_s = actual_rad_s;
        }
    }

    /// SYNC: apply the latched target (synchronous RPDO), then send the synchronous TPDOs due,
    /// sampled now.
    pub fn on_sync(&mut self, reading: WheelReading, out: &mut VecDeque<Frame>) {
        let reading = match self.stuck_angle_rad {
            // A stuck encoder: the drive sees its wheel stand still where it stuck.
            Some(angle_rad) => WheelReading { speed_rad_s: 0.0, angle_rad, ..reading },
            None => reading,
        };
        self.last_reading = Some(reading);
        self.live_speed_rad_s = reading.speed_rad_s;
        if !self.nmt.pdo_allowed() {
            return;
        }
        if self.state == State::OperationEnabled && self.pdos.rpdo_is_synchronous() {
            self.applied_target_rad_s = self.latched_target_rad_s;
        }
        for i in 0..2 {
            if self.pdos.due_at_sync(i) {
                out.push_back(self.tpdo_frame(i));
            }
        }
    }

    /// The statusword now: the state, remote, voltage enabled, target reached.
    fn statusword(&self) -> Statusword {
        let mut flags = Statusword::REMOTE;
        if matches!(
            self.state,
            State::ReadyToSwitchOn | State::SwitchedOn | State::OperationEnabled | State::QuickStopActive
        ) {
            flags |= Statusword::VOLTAGE_ENABLED;
        }
        if (self.demand_rad_s() - self.live_speed_rad_s).abs() < TARGET_WINDOW_RAD_S {
            flags |= Statusword::TARGET_REACHED;
        }
        Statusword::new(self.state, flags)
    }

    /// Whether `entry` may be mapped into RPDO1 (`receive`) or a TPDO: the object exists, is
    /// mappable, is written by an RPDO or read by a TPDO, and has the entry's width.
    fn mappable(&self, entry: MappingEntry, receive: bool) -> bool {
        let address = entry.address();
        find(&self.dictionary, address.index, address.sub).is_some_and(|e| {
            e.pdo_mappable
                && u32::from(e.data_type.bytes()) * 8 == u32::from(entry.bits())
                && (e.access == Access::Rww) == receive
        })
    }

    /// Serve an SDO request addressed to this node: its answers in order, none to a client's
    /// abort. A controlword
    /// written by SDO acts at once, as one from RPDO1 does.
    pub fn on_sdo(&mut self, request: SdoRequest, actual_rad_s: f64, out: &mut VecDeque<Frame>) -> Vec<SdoResponse> {
        match request {
            SdoRequest::Download { address, value, len }
                if address == (ObjectAddress { index: objects::CONTROLWORD, sub: 0 }) =>
            {
                if len != 2 && len != 0 {
                    return vec![SdoResponse::Abort { address, code: abort::LENGTH_MISMATCH }];
                }
                self.apply_controlword(Controlword(value as u16), actual_rad_s, out);
                vec![SdoResponse::DownloadDone { address }]
            }
            _ => self.serve(request),
        }
    }
}

impl SdoServer for EmulatedDrive {
    fn write(&mut self, address: ObjectAddress, value: u32, len: u8) -> Result<(), u32> {
        let expect_len = |n: u8| {
            if len == n { Ok(()) } else { Err(abort::LENGTH_MISMATCH) }
        };
        if let Some(pdo) = PdoObject::of(address.index) {
            // CiA 301: PDO parameters are changed in pre-operational.
            if self.nmt == NmtState::Operational {
                return Err(abort::WRONG_DEVICE_STATE);
            }
            let result = match pdo {
                PdoObject::Communication(i) => self.pdos.parameters[i].write_communication(address.sub, value, len),
                PdoObject::Mapping(i) => {
                    let receive = i == 0;
                    let allowed: Vec<MappingEntry> = (0..8)
                        .filter_map(|sub| self.pdos.parameters[i].read_mapping(sub + 1).ok())
                        .map(|(v, _)| MappingEntry(v))
                        .chain([MappingEntry(value)])
                        .filter(|e| self.mappable(*e, receive))
                        .collect();
                    self.pdos.parameters[i].write_mapping(address.sub, value, len, |e| allowed.contains(&e))
                }
            };
            self.pdos.reconfigured();
            return result;
        }
        match (address.index, address.sub) {
            (objects::MODES_OF_OPERATION, 0) => {
                expect_len(1)?;
                // Only the modes 0x6502 lists (and 0, no mode) are accepted.
                let mode = ModeOfOperation::from_code(value as u8 as i8);
                if !matches!(mode, ModeOfOperation::CyclicSynchronousVelocity | ModeOfOperation::Other(0)) {
                    return Err(abort::VALUE_OUT_OF_RANGE);
                }
                self.mode = mode;
            }
            (objects::ABORT_CONNECTION_OPTION_CODE, 0) => {
                expect_len(2)?;
                self.abort_connection =
                    AbortConnectionOption::from_code(value as u16 as i16).ok_or(abort::VALUE_OUT_OF_RANGE)?;
            }
            (objects::QUICK_STOP_OPTION_CODE, 0) => {
                expect_len(2)?;
                self.quick_stop = QuickStopOption::from_code(value as u16 as i16).ok_or(abort::VALUE_OUT_OF_RANGE)?;
            }
            (
                objects::SHUTDOWN_OPTION_CODE
                | objects::DISABLE_OPERATION_OPTION_CODE
                | objects::HALT_OPTION_CODE
                | objects::FAULT_REACTION_OPTION_CODE,
                0,
            ) => {
                expect_len(2)?;
                let slot = usize::from(address.index - objects::SHUTDOWN_OPTION_CODE);
                // CiA 402 §6.3: shutdown and disable operation take 0–1, halt and fault
                // reaction 0–4.
                let highest = if slot < 2 { 1 } else { 4 };
                let code = value as u16 as i16;
                if !(0..=highest).contains(&code) {
                    return Err(abort::VALUE_OUT_OF_RANGE);
                }
                self.option_codes[slot] = code;
            }
            (objects::QUICK_STOP_DECELERATION | objects::PROFILE_DECELERATION, 0) => {
                if address.index == objects::QUICK_STOP_DECELERATION
                    && !self.profile.facts().has_quick_stop_deceleration
                {
                    return Err(abort::OBJECT_DOES_NOT_EXIST);
                }
                expect_len(4)?;
                if value == 0 {
                    return Err(abort::VALUE_OUT_OF_RANGE);
                }
                let rad_s2 = self.units.acceleration_rad_s2(value);
                if address.index == objects::QUICK_STOP_DECELERATION {
                    self.quick_stop_decel_rad_s2 = rad_s2;
                } else {
                    self.profile_decel_rad_s2 = rad_s2;
                }
            }
            (PRODUCER_TIME_INDEX, 0) => {
                expect_len(2)?;
                self.producer_time_ms = value as u16;
            }
            (CONSUMER_TIME_INDEX, 1) => {
                expect_len(4)?;
                self.consumer = ConsumerEntry::from_u32(value).map(HeartbeatMonitor::new);
            }
            (objects::TARGET_VELOCITY, 0) => {
                return Err(abort::WRONG_DEVICE_STATE);
            }
            (index, sub) => {
                return Err(match find(&self.dictionary, index, sub) {
                    Some(_) => abort::READ_ONLY,
                    None if find(&self.dictionary, index, 0).is_some() => abort::SUB_INDEX_DOES_NOT_EXIST,
                    None => abort::OBJECT_DOES_NOT_EXIST,
                });
            }
        }
        Ok(())
    }

    fn read(&self, address: ObjectAddress) -> Result<(u32, u8), u32> {
        let units = &self.units;
        let i32_counts = |counts: i32| counts as u32;
        if let Some(pdo) = PdoObject::of(address.index) {
            return match pdo {
                PdoObject::Communication(i) => self.pdos.parameters[i].read_communication(address.sub),
                PdoObject::Mapping(i) => self.pdos.parameters[i].read_mapping(address.sub),
            };
        }
        Ok(match (address.index, address.sub) {
            (objects::STATUSWORD, 0) => (u32::from(self.statusword().0), 2),
            (objects::MODES_OF_OPERATION_DISPLAY | objects::MODES_OF_OPERATION, 0) => {
                (u32::from(self.mode.code() as u8), 1)
            }
            (objects::QUICK_STOP_OPTION_CODE, 0) => (u32::from(self.quick_stop.code() as u16), 2),
            (objects::ABORT_CONNECTION_OPTION_CODE, 0) => (u32::from(self.abort_connection.code() as u16), 2),
            (
                objects::SHUTDOWN_OPTION_CODE
                | objects::DISABLE_OPERATION_OPTION_CODE
                | objects::HALT_OPTION_CODE
                | objects::FAULT_REACTION_OPTION_CODE,
                0,
            ) => (u32::from(self.option_codes[usize::from(address.index - objects::SHUTDOWN_OPTION_CODE)] as u16), 2),
            (objects::QUICK_STOP_DECELERATION, 0) if self.profile.facts().has_quick_stop_deceleration => {
                (units.acceleration_counts(self.quick_stop_decel_rad_s2), 4)
            }
            (objects::PROFILE_DECELERATION, 0) => (units.acceleration_counts(self.profile_decel_rad_s2), 4),
            (objects::ERROR_CODE, 0) => (u32::from(self.error_code), 2),
            (PRODUCER_TIME_INDEX, 0) => (u32::from(self.producer_time_ms), 2),
            (CONSUMER_TIME_INDEX, 0) => (1, 1),
            (CONSUMER_TIME_INDEX, 1) => (self.consumer.map_or(0, |c| c.entry().to_u32()), 4),
            // CiA 301 §7.5.2.2: bit 0 = generic error.
            (0x1001, 0) => (u32::from(self.state == State::Fault || self.state == State::FaultReactionActive), 1),
            (objects::CONTROLWORD, 0) => (u32::from(self.last_controlword.0), 2),
            (objects::TARGET_VELOCITY, 0) => (i32_counts(units.velocity_counts(self.latched_target_rad_s)), 4),
            (objects::VELOCITY_ACTUAL, 0) => {
                (i32_counts(units.velocity_counts(self.last_reading.map_or(0.0, |r| r.speed_rad_s))), 4)
            }
            // The encoder counter wraps like a real one: the count is modular.
            (objects::POSITION_ACTUAL, 0) => {
                (i32_counts(units.position_counts(self.last_reading.map_or(0.0, |r| r.angle_rad))), 4)
            }
            (objects::TORQUE_ACTUAL, 0) => {
                let permille = self.last_reading.map_or(0.0, |r| r.torque_permille);
                (to_counts(permille, 1.0, i64::from(i16::MIN), i64::from(i16::MAX)) as i16 as u16 as u32, 2)
            }
            // The rest (identity, device type, supported modes) is constant: the dictionary's value.
            (index, sub) => {
                let entry =
                    find(&self.dictionary, index, sub).ok_or(if find(&self.dictionary, index, 0).is_some() {
                        abort::SUB_INDEX_DOES_NOT_EXIST
                    } else {
                        abort::OBJECT_DOES_NOT_EXIST
                    })?;
                let value = entry.default.for_node(self.node.get()).ok_or(abort::OBJECT_DOES_NOT_EXIST)?;
                (value, entry.data_type.bytes())
            }
        })
    }

    fn read_long(&self, address: ObjectAddress) -> Option<Vec<u8>> {
        match find(&self.dictionary, address.index, address.sub)?.default {
            DefaultValue::Text(text) => {
                Some(self.texts.get(&address).cloned().unwrap_or_else(|| text.as_bytes().to_vec()))
            }
            _ => None,
        }
    }

    fn write_long(&mut self, address: ObjectAddress, data: &[u8]) -> Result<(), u32> {
        let entry = find(&self.dictionary, address.index, address.sub).ok_or(abort::OBJECT_DOES_NOT_EXIST)?;
        match (entry.default, entry.access) {
            (DefaultValue::Text(_), Access::Rw) if data.len() <= MAX_TEXT_BYTES => {
                self.texts.insert(address, data.to_vec());
                Ok(())
            }
            (DefaultValue::Text(_), Access::Rw) => Err(abort::LENGTH_TOO_HIGH),
            (DefaultValue::Text(_), _) => Err(abort::READ_ONLY),
            _ => Err(abort::LENGTH_TOO_HIGH),
        }
    }

    fn transfer(&mut self) -> &mut SdoTransfer {
        &mut self.sdo
    }
}

#[cfg(test)]
mod tests {
    const STILL: WheelReading = WheelReading { speed_rad_s: 0.0, angle_rad: 0.0, torque_permille: 0.0 };
    use super::*;
    use cmor_protocol::network::RobotNetwork;
    use cmor_protocol::robot::{DriveCommand, RobotMessage, Wheel};

    const CONTROLLER_NODE: NodeId = NodeId::from_const(0x7F);

    const MS: fn(u64) -> Duration = Duration::from_millis;

    fn operational_drive() -> (EmulatedDrive, VecDeque<Frame>) {
        let mut drive = EmulatedDrive::new(NodeId::from_const(2), DriveProfile::Cmor, DriveSettings::default());
        let mut out = VecDeque::new();
        drive.tick(MS(0), 0.0, 0.0, &mut out);
        let address = ObjectAddress { index: objects::MODES_OF_OPERATION, sub: 0 };
        assert_eq!(
            drive.on_sdo(SdoRequest::Download { address, value: 9, len: 1 }, 0.0, &mut VecDeque::new()).pop().unwrap(),
            SdoResponse::DownloadDone { address }
        );
        drive.on_nmt(NmtCommand::StartRemoteNode, 0.0, &mut VecDeque::new());
        (drive, out)
    }

    /// RPDO1 as the controller sends it to the front-right drive (node 2).
    fn rpdo(command: Command, target_rad_s: f64) -> Frame {
        RobotNetwork::default().encode(&RobotMessage::DriveCommand(DriveCommand {
            wheel: Wheel::FrontRight,
            controlword: Controlword::for_command(command),
            target_velocity_rad_s: target_rad_s,
        }))
    }

    fn command(drive: &mut EmulatedDrive, command: Command, target_rad_s: f64, out: &mut VecDeque<Frame>) {
        drive.on_rpdo(&rpdo(command, target_rad_s), 0.0, out).unwrap();
    }

    fn enable(drive: &mut EmulatedDrive, out: &mut VecDeque<Frame>) {
        for step in [Command::Shutdown, Command::SwitchOn, Command::EnableOperation] {
            command(drive, step, 0.0, out);
        }
        assert_eq!(drive.state(), State::OperationEnabled);
    }

    #[test]
    fn boot_up_is_sent_once_and_enters_pre_operational() {
        let mut drive = EmulatedDrive::new(NodeId::from_const(4), DriveProfile::Cmor, DriveSettings::default());
        let mut out = VecDeque::new();
        drive.tick(MS(0), 0.0, 0.0, &mut out);
        drive.tick(MS(1), 0.001, 0.0, &mut out);
        assert_eq!(out.iter().map(ToString::to_string).collect::<Vec<_>>(), ["704#00"]);
        assert_eq!(drive.nmt_state(), NmtState::PreOperational);
        assert_eq!(drive.state(), State::SwitchOnDisabled);
    }

    #[test]
    fn target_is_applied_at_the_next_sync_only_when_enabled() {
        let (mut drive, mut out) = operational_drive();
        command(&mut drive, Command::Shutdown, 5.0, &mut out);
        drive.on_sync(STILL, &mut out);
        assert_eq!(drive.demand_rad_s(), 0.0);
        enable(&mut drive, &mut out);
        command(&mut drive, Command::EnableOperation, 5.0, &mut out);
        assert_eq!(drive.demand_rad_s(), 0.0, "applied before SYNC");
        drive.on_sync(STILL, &mut out);
        assert_eq!(drive.demand_rad_s(), 5.0);
    }

    #[test]
    fn a_target_beyond_the_motors_top_speed_drives_the_wheel_at_the_top_speed() {
        let (mut drive, mut out) = operational_drive();
        enable(&mut drive, &mut out);
        // A rogue RPDO's target: 2·10⁶ rad/s (i32::MAX in 0.001 rad/s).
        command(&mut drive, Command::EnableOperation, 2.1e6, &mut out);
        drive.on_sync(STILL, &mut out);
        assert_eq!(drive.demand_rad_s(), MAX_WHEEL_SPEED_RAD_S);
        command(&mut drive, Command::EnableOperation, -2.1e6, &mut out);
        drive.on_sync(STILL, &mut out);
        assert_eq!(drive.demand_rad_s(), -MAX_WHEEL_SPEED_RAD_S);
    }

    #[test]
    fn pdos_are_ignored_before_nmt_start() {
        let mut drive = EmulatedDrive::new(NodeId::from_const(2), DriveProfile::Cmor, DriveSettings::default());
        let mut out = VecDeque::new();
        drive.tick(MS(0), 0.0, 0.0, &mut out);
        command(&mut drive, Command::Shutdown, 0.0, &mut out);
        assert_eq!(drive.state(), State::SwitchOnDisabled);
        out.clear();
        drive.on_sync(STILL, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn quick_stop_ramps_at_the_configured_deceleration_then_disables() {
        let (mut drive, mut out) = operational_drive();
        enable(&mut drive, &mut out);
        drive.on_rpdo(&rpdo(Command::QuickStop, 10.0), 10.0, &mut out).unwrap();
        assert_eq!(drive.state(), State::QuickStopActive);
        // 100 rad/s² from 10 rad/s: 5 rad/s after 50 ms, stopped after 100 ms.
        for ms in 1..=50 {
            drive.tick(MS(ms), 0.001, drive.demand_rad_s(), &mut out);
        }
        assert!((drive.demand_rad_s() - 5.0).abs() < 1e-9);
        for ms in 51..=101 {
            drive.tick(MS(ms), 0.001, drive.demand_rad_s(), &mut out);
        }
        assert_eq!(drive.state(), State::SwitchOnDisabled);
    }

    #[test]
    fn master_heartbeat_loss_faults_the_drive_with_emcy_and_fault_reset_needs_a_rising_edge() {
        let (mut drive, mut out) = operational_drive();
        let entry = ConsumerEntry { producer: CONTROLLER_NODE, time_ms: 100 };
        write(&mut drive, CONSUMER_TIME_INDEX, 1, entry.to_u32(), 4);
        write(&mut drive, objects::ABORT_CONNECTION_OPTION_CODE, 0, 1, 2);
        enable(&mut drive, &mut out);
        drive.on_heartbeat(HeartbeatFrame { node: CONTROLLER_NODE, state: NmtState::Operational }, MS(0));
        out.clear();
        drive.tick(MS(100), 0.001, 0.0, &mut out);
        assert_eq!(drive.state(), State::OperationEnabled);
        drive.tick(MS(101), 0.001, 0.0, &mut out);
        drive.tick(MS(102), 0.001, 0.0, &mut out);
        assert_eq!(drive.state(), State::Fault);
        assert_eq!(out.front().map(ToString::to_string).as_deref(), Some("082#3081010000000000"));
        // The first reset is a rising edge of bit 7.
        command(&mut drive, Command::FaultReset, 0.0, &mut out);
        assert_eq!(drive.state(), State::SwitchOnDisabled);
        drive.raise_fault(codes::OVER_CURRENT, 0.0, &mut out);
        drive.tick(MS(103), 0.001, 0.0, &mut out);
        assert_eq!(drive.state(), State::Fault);
        command(&mut drive, Command::FaultReset, 0.0, &mut out);
        assert_eq!(drive.state(), State::Fault, "no new rising edge");
        command(&mut drive, Command::DisableVoltage, 0.0, &mut out);
        command(&mut drive, Command::FaultReset, 0.0, &mut out);
        assert_eq!(drive.state(), State::SwitchOnDisabled);
    }

    fn write(drive: &mut EmulatedDrive, index: u16, sub: u8, value: u32, len: u8) {
        let address = ObjectAddress { index, sub };
        let response =
            drive.on_sdo(SdoRequest::Download { address, value, len }, 0.0, &mut VecDeque::new()).pop().unwrap();
        assert_eq!(response, SdoResponse::DownloadDone { address });
    }

    /// An operational, enabled drive running at 10 rad/s with this abort connection option.
    fn running_drive(abort_connection_option: u32) -> (EmulatedDrive, VecDeque<Frame>) {
        let (mut drive, mut out) = operational_drive();
        write(&mut drive, objects::ABORT_CONNECTION_OPTION_CODE, 0, abort_connection_option, 2);
        enable(&mut drive, &mut out);
        command(&mut drive, Command::EnableOperation, 10.0, &mut out);
        drive.on_sync(STILL, &mut out);
        assert_eq!(drive.demand_rad_s(), 10.0);
        out.clear();
        (drive, out)
    }

    #[test]
    fn leaving_operational_with_no_abort_action_keeps_the_last_set_point() {
        let (mut drive, mut out) = running_drive(0);
        drive.on_nmt(NmtCommand::EnterPreOperational, 10.0, &mut out);
        assert_eq!((drive.state(), drive.demand_rad_s()), (State::OperationEnabled, 10.0));
        // Its RPDOs are ignored now: a quick stop by PDO does not reach it …
        drive.on_rpdo(&rpdo(Command::QuickStop, 0.0), 10.0, &mut out).unwrap();
        assert_eq!(drive.state(), State::OperationEnabled);
        // … the controlword written by SDO does.
        let address = ObjectAddress { index: objects::CONTROLWORD, sub: 0 };
        let word = u32::from(Controlword::for_command(Command::QuickStop).0);
        let response =
            drive.on_sdo(SdoRequest::Download { address, value: word, len: 2 }, 10.0, &mut out).pop().unwrap();
        assert_eq!(response, SdoResponse::DownloadDone { address });
        assert_eq!(drive.state(), State::QuickStopActive);
    }

    #[test]
    fn leaving_operational_applies_the_abort_connection_option() {
        for (option, command, expected) in [
            (3, NmtCommand::EnterPreOperational, State::QuickStopActive),
            (3, NmtCommand::StopRemoteNode, State::QuickStopActive),
            (2, NmtCommand::EnterPreOperational, State::SwitchOnDisabled),
            (1, NmtCommand::StopRemoteNode, State::FaultReactionActive),
        ] {
            let (mut drive, mut out) = running_drive(option);
            drive.on_nmt(command, 10.0, &mut out);
            assert_eq!(drive.state(), expected, "option {option}, {command:?}");
        }
        // Quick stop ramps the wheel down from its speed at 100 rad/s².
        let (mut drive, mut out) = running_drive(3);
        drive.on_nmt(NmtCommand::EnterPreOperational, 10.0, &mut out);
        for ms in 1..=50 {
            drive.tick(MS(ms), 0.001, drive.demand_rad_s(), &mut out);
        }
        assert!((drive.demand_rad_s() - 5.0).abs() < 1e-9, "{}", drive.demand_rad_s());
    }

    #[test]
    fn a_lost_master_heartbeat_quick_stops_with_option_3_and_reports_it() {
        let (mut drive, mut out) = running_drive(3);
        let entry = ConsumerEntry { producer: CONTROLLER_NODE, time_ms: 100 };
        write(&mut drive, CONSUMER_TIME_INDEX, 1, entry.to_u32(), 4);
        drive.on_heartbeat(HeartbeatFrame { node: CONTROLLER_NODE, state: NmtState::Operational }, MS(0));
        drive.tick(MS(101), 0.001, 10.0, &mut out);
        assert_eq!(drive.state(), State::QuickStopActive);
        assert_eq!(out.front().map(ToString::to_string).as_deref(), Some("082#3081110000000000"));
    }

    #[test]
    fn reset_node_returns_the_abort_connection_option_to_its_power_on_value() {
        let (mut drive, mut out) = running_drive(3);
        drive.on_nmt(NmtCommand::ResetNode, 10.0, &mut out);
        let address = ObjectAddress { index: objects::ABORT_CONNECTION_OPTION_CODE, sub: 0 };
        assert_eq!(
            drive.on_sdo(SdoRequest::Upload { address }, 0.0, &mut out).pop().unwrap(),
            SdoResponse::Uploaded { address, value: 0, len: 2 }
        );
        let bad = drive.on_sdo(SdoRequest::Download { address, value: 7, len: 2 }, 0.0, &mut out).pop().unwrap();
        assert_eq!(bad, SdoResponse::Abort { address, code: abort::VALUE_OUT_OF_RANGE });
    }

    #[test]
    fn sdo_to_an_unknown_object_is_aborted() {
        let (mut drive, _) = operational_drive();
        let address = ObjectAddress { index: 0x2FFF, sub: 0 };
        assert_eq!(
            drive.on_sdo(SdoRequest::Upload { address }, 0.0, &mut VecDeque::new()).pop().unwrap(),
            SdoResponse::Abort { address, code: abort::OBJECT_DOES_NOT_EXIST }
        );
        let address = ObjectAddress { index: objects::MODES_OF_OPERATION, sub: 0 };
        assert_eq!(
            drive.on_sdo(SdoRequest::Download { address, value: 9, len: 4 }, 0.0, &mut VecDeque::new()).pop().unwrap(),
            SdoResponse::Abort { address, code: abort::LENGTH_MISMATCH }
        );
    }

    #[test]
    fn velocity_mode_other_than_csv_ignores_the_target() {
        let mut drive = EmulatedDrive::new(NodeId::from_const(2), DriveProfile::Cmor, DriveSettings::default());
        let mut out = VecDeque::new();
        drive.tick(MS(0), 0.0, 0.0, &mut out);
        drive.on_nmt(NmtCommand::StartRemoteNode, 0.0, &mut VecDeque::new());
        enable(&mut drive, &mut out);
        command(&mut drive, Command::EnableOperation, 5.0, &mut out);
        drive.on_sync(STILL, &mut out);
        assert_eq!(drive.demand_rad_s(), 0.0);
    }

    #[test]
    fn every_object_of_every_profiles_dictionary_is_served_with_its_width_and_constant_value() {
        for profile in DriveProfile::ALL {
            every_object_is_served(profile);
        }
    }

    fn every_object_is_served(profile: DriveProfile) {
        use cmor_protocol::drive_dictionary::drive_objects;
        let mut drive = EmulatedDrive::new(NodeId::from_const(3), profile, DriveSettings::default());
        let node = drive.node().get();
        for entry in drive_objects(profile).into_iter().flat_map(|o| o.entries) {
            let address = ObjectAddress { index: entry.index, sub: entry.sub };
            match drive.on_sdo(SdoRequest::Upload { address }, 0.0, &mut VecDeque::new()).pop().unwrap() {
                SdoResponse::UploadInitiated { size, .. } => {
                    let DefaultValue::Text(text) = entry.default else { panic!("{}: segmented", entry.name) };
                    assert_eq!(size as usize, text.len(), "{}", entry.name);
                }
                SdoResponse::Uploaded { value, len, .. } => {
                    assert_eq!(len, entry.data_type.bytes(), "{:04X}sub{} {}", entry.index, entry.sub, entry.name);
                    if entry.access == Access::Const {
                        assert_eq!(Some(value), entry.default.for_node(node), "{}", entry.name);
                    }
                }
                other => panic!("{:04X}sub{} {}: {other:?}", entry.index, entry.sub, entry.name),
            }
            if entry.access == Access::Const {
                let written = drive.on_sdo(
                    SdoRequest::Download { address, value: 0, len: entry.data_type.bytes() },
                    0.0,
                    &mut VecDeque::new(),
                );
                assert!(
                    matches!(written[..], [SdoResponse::Abort { code: abort::READ_ONLY, .. }]),
                    "{}: {written:?}",
                    entry.name
                );
            }
        }
        let missing = drive.on_sdo(
            SdoRequest::Upload { address: ObjectAddress { index: 0x1A01, sub: 9 } },
            0.0,
            &mut VecDeque::new(),
        );
        assert!(
            matches!(missing[..], [SdoResponse::Abort { code: abort::SUB_INDEX_DOES_NOT_EXIST, .. }]),
            "{missing:?}"
        );
    }

    fn upload(drive: &mut EmulatedDrive, index: u16, sub: u8) -> SdoResponse {
        drive
            .on_sdo(SdoRequest::Upload { address: ObjectAddress { index, sub } }, 0.0, &mut VecDeque::new())
            .pop()
            .unwrap()
    }

    fn download(drive: &mut EmulatedDrive, index: u16, sub: u8, value: u32, len: u8) -> SdoResponse {
        let request = SdoRequest::Download { address: ObjectAddress { index, sub }, value, len };
        drive.on_sdo(request, 0.0, &mut VecDeque::new()).pop().unwrap()
    }

    fn booted(profile: DriveProfile) -> (EmulatedDrive, VecDeque<Frame>) {
        let mut drive = EmulatedDrive::new(NodeId::from_const(2), profile, DriveSettings::default());
        let mut out = VecDeque::new();
        drive.tick(MS(0), 0.0, 0.0, &mut out);
        out.clear();
        (drive, out)
    }

    #[test]
    fn pdos_are_remapped_in_pre_operational_only_and_the_new_mapping_is_sent() {
        let (mut drive, mut out) = booted(DriveProfile::Cmor);
        // CiA 301's sequence: TPDO1 becomes the statusword alone.
        for (index, sub, value, len) in [
            (0x1800, 1, 0x8000_0182, 4),
            (0x1A00, 0, 0, 1),
            (0x1A00, 1, 0x6041_0010, 4),
            (0x1A00, 0, 1, 1),
            (0x1800, 1, 0x182, 4),
        ] {
            assert!(
                matches!(download(&mut drive, index, sub, value, len), SdoResponse::DownloadDone { .. }),
                "{index:04X}:{sub}"
            );
        }
        drive.on_nmt(NmtCommand::StartRemoteNode, 0.0, &mut out);
        assert!(matches!(
            download(&mut drive, 0x1800, 2, 2, 1),
            SdoResponse::Abort { code: abort::WRONG_DEVICE_STATE, .. }
        ));
        drive.on_sync(STILL, &mut out);
        let tpdo1 = out.iter().find(|f| f.id() == cmor_protocol::CanId::Standard(0x182)).unwrap();
        assert_eq!(tpdo1.data(), [0x40, 0x06], "statusword only: switch on disabled, remote, target reached");
    }

    #[test]
    fn a_mapping_of_an_object_that_cannot_be_mapped_is_refused() {
        let (mut drive, _) = booted(DriveProfile::Cmor);
        download(&mut drive, 0x1800, 1, 0x8000_0182, 4);
        download(&mut drive, 0x1A00, 0, 0, 1);
        // The controlword is written by an RPDO, not read into a TPDO; 0x6060 maps nowhere.
        for entry in [0x6040_0010, 0x6060_0008, 0x606C_0010] {
            assert!(
                matches!(download(&mut drive, 0x1A00, 1, entry, 4), SdoResponse::Abort { code: abort::CANNOT_MAP, .. }),
                "0x{entry:08X}"
            );
        }
    }

    #[test]
    fn a_vendor_rpm_drive_starts_event_driven_with_the_statusword_alone() {
        let (mut drive, mut out) = booted(DriveProfile::VendorRpm);
        drive.on_nmt(NmtCommand::StartRemoteNode, 0.0, &mut out);
        drive.tick(MS(1), 0.001, 0.0, &mut out);
        assert_eq!(out.iter().map(ToString::to_string).collect::<Vec<_>>(), ["182#4006"]);
        // Nothing new, nothing sent; a change of state is.
        out.clear();
        drive.tick(MS(2), 0.001, 0.0, &mut out);
        assert!(out.is_empty());
        let shutdown = Frame::new(cmor_protocol::CanId::Standard(0x202), &[0x06, 0x00]).unwrap();
        drive.on_rpdo(&shutdown, 0.0, &mut out).unwrap();
        drive.tick(MS(3), 0.001, 0.0, &mut out);
        assert_eq!(out.iter().map(ToString::to_string).collect::<Vec<_>>(), ["182#3106"]);
        // TPDO2 is off until a master enables it.
        assert!(matches!(upload(&mut drive, 0x1801, 1), SdoResponse::Uploaded { value: 0x8000_0282, .. }));
    }

    #[test]
    fn the_vendor_rpm_drive_counts_motor_rpm_behind_its_gear() {
        let (mut drive, mut out) = booted(DriveProfile::VendorRpm);
        let reading =
            WheelReading { speed_rad_s: std::f64::consts::TAU, angle_rad: std::f64::consts::TAU, torque_permille: 0.0 };
        drive.on_sync(reading, &mut out);
        // One wheel turn per second behind 30:1 is 1800 motor rpm; one turn is 30 × 4096 increments.
        assert!(matches!(upload(&mut drive, 0x606C, 0), SdoResponse::Uploaded { value: 1800, .. }));
        assert!(matches!(upload(&mut drive, 0x6064, 0), SdoResponse::Uploaded { value: 122_880, .. }));
        assert!(matches!(upload(&mut drive, 0x6091, 1), SdoResponse::Uploaded { value: 30, .. }));
    }

    #[test]
    fn only_the_modes_the_drive_supports_are_accepted() {
        let (mut drive, _) = booted(DriveProfile::Cmor);
        assert!(matches!(upload(&mut drive, 0x6502, 0), SdoResponse::Uploaded { value: 0x100, .. }));
        for mode in [3u32, 8, 0xFF] {
            let refused = download(&mut drive, objects::MODES_OF_OPERATION, 0, mode, 1);
            assert!(matches!(refused, SdoResponse::Abort { code: abort::VALUE_OUT_OF_RANGE, .. }), "{mode}");
        }
        assert!(matches!(
            upload(&mut drive, objects::MODES_OF_OPERATION_DISPLAY, 0),
            SdoResponse::Uploaded { value: 0, .. }
        ));
        let (mut vendor, _) = booted(DriveProfile::VendorIncrements);
        assert!(matches!(
            upload(&mut vendor, 0x6502, 0),
            SdoResponse::Abort { code: abort::OBJECT_DOES_NOT_EXIST, .. }
        ));
        assert!(matches!(
            upload(&mut vendor, 0x6085, 0),
            SdoResponse::Abort { code: abort::OBJECT_DOES_NOT_EXIST, .. }
        ));
    }

    #[test]
    fn quick_stop_option_5_ramps_on_the_profile_deceleration_and_holds() {
        let (mut drive, mut out) = operational_drive();
        write(&mut drive, objects::QUICK_STOP_OPTION_CODE, 0, 5, 2);
        write(&mut drive, objects::PROFILE_DECELERATION, 0, 50_000, 4);
        enable(&mut drive, &mut out);
        drive.on_rpdo(&rpdo(Command::QuickStop, 10.0), 10.0, &mut out).unwrap();
        // 50 rad/s² from 10 rad/s: 5 rad/s after 100 ms, held in quick stop active at 0.
        for ms in 1..=100 {
            drive.tick(MS(ms), 0.001, drive.demand_rad_s(), &mut out);
        }
        assert!((drive.demand_rad_s() - 5.0).abs() < 1e-9, "{}", drive.demand_rad_s());
        for ms in 101..=250 {
            drive.tick(MS(ms), 0.001, drive.demand_rad_s(), &mut out);
        }
        assert_eq!((drive.state(), drive.demand_rad_s()), (State::QuickStopActive, 0.0));
    }

    #[test]
    fn reset_communication_restores_the_power_on_pdos_and_boots_again() {
        let (mut drive, mut out) = booted(DriveProfile::VendorRpm);
        download(&mut drive, 0x1800, 1, 0x8000_0182, 4);
        download(&mut drive, 0x1800, 2, 1, 1);
        drive.on_nmt(NmtCommand::ResetCommunication, 0.0, &mut out);
        drive.tick(MS(1), 0.001, 0.0, &mut out);
        assert_eq!(out.back().map(ToString::to_string).as_deref(), Some("702#00"));
        assert!(matches!(upload(&mut drive, 0x1800, 1), SdoResponse::Uploaded { value: 0x182, .. }));
        assert!(matches!(upload(&mut drive, 0x1800, 2), SdoResponse::Uploaded { value: 255, .. }));
    }

    #[test]
    fn every_request_it_does_not_serve_gets_an_abort() {
        let (mut drive, _) = booted(DriveProfile::Cmor);
        let address = ObjectAddress { index: 0x1008, sub: 0 };
        for request in [
            SdoRequest::Unsupported { address, command: 0xE0 },
            SdoRequest::UploadSegment { toggle: false },
            SdoRequest::DownloadSegment { toggle: false, data: [0; 7], len: 7, last: true },
            SdoRequest::BlockUploadStart,
        ] {
            let response = drive.on_sdo(request, 0.0, &mut VecDeque::new());
            assert!(
                matches!(response[..], [SdoResponse::Abort { code: abort::COMMAND_SPECIFIER_INVALID, .. }]),
                "{request:?}"
            );
        }
        // A client's own abort is not answered.
        assert_eq!(drive.on_sdo(SdoRequest::Abort { address, code: 0 }, 0.0, &mut VecDeque::new()), []);
    }
}
