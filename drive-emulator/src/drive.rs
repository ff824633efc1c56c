//! One emulated CiA 402 wheel drive in cyclic synchronous velocity mode: the NMT slave, the
//! power drive state machine, the SDO server for its configuration objects, the heartbeat
//! producer (0x1017) and consumer (0x1016), and its PDOs.
//!
//! RPDO1 is synchronous (CiA 301 transmission type 1): the target velocity received during a
//! cycle is applied at the next SYNC, and the TPDOs sampled at that SYNC. The controlword acts
//! on reception, as drives process it.

use std::collections::VecDeque;
use std::time::Duration;

use cmor_protocol::Frame;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::emcy::{EmcyFrame, codes};
use cmor_protocol::cia301::heartbeat::{
    CONSUMER_TIME_INDEX, ConsumerEntry, HeartbeatFrame, HeartbeatMonitor, PRODUCER_TIME_INDEX,
};
use cmor_protocol::cia301::nmt::{NmtCommand, NmtState};
use cmor_protocol::cia301::sdo::{ObjectAddress, SdoRequest, SdoResponse, SdoServer, abort};
use cmor_protocol::cia402::{
    AbortConnectionOption, Command, Controlword, ModeOfOperation, QuickStopOption, State, Statusword, objects,
};
use cmor_protocol::counts::{round_to_i64, to_counts};
use cmor_protocol::drive_dictionary::drive_entry;
use cmor_protocol::robot::{
    DriveCommand, DrivePosition, DriveStatus, POSITION_COUNTS_PER_RAD, RobotMessage, VELOCITY_COUNTS_PER_RAD_S, Wheel,
};

use crate::injection::WheelFaults;
use crate::plant_model::WheelReading;

/// A physical value as the i32 count an SDO upload carries (two's complement in the u32).
fn counts_i32(value: f64, counts_per_unit: f64) -> u32 {
    to_counts(value, counts_per_unit, i64::from(i32::MIN), i64::from(i32::MAX)) as i32 as u32
}

/// |velocity| below which a stopping drive counts as stopped.
const STANDSTILL_RAD_S: f64 = 0.01;
/// |actual − target| within which statusword bit 10 (target reached) is set.
const TARGET_WINDOW_RAD_S: f64 = 0.05;

/// Emulated drive settings that are not configured over the bus.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriveSettings {
    /// Power-on value of 0x6085, the quick-stop deceleration.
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
    wheel: Wheel,
    node: NodeId,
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
    /// The last SYNC's reading, for the actual-value objects served by SDO.
    last_reading: Option<WheelReading>,
    // Injected faults (the scenario's timeline).
    heartbeat_muted: bool,
    refuses_enable: bool,
    /// The angle the encoder stuck at.
    stuck_angle_rad: Option<f64>,
}

impl EmulatedDrive {
    /// The drive of `wheel`, powered on (NMT initialising, switch-on disabled).
    pub fn new(wheel: Wheel, settings: DriveSettings) -> Self {
        Self {
            wheel,
            node: wheel.drive_node(),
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

    /// Its NMT state.
    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }

    /// The wheel speed the drive's velocity loop is asked for now.
    pub fn demand_rad_s(&self) -> f64 {
        match self.state {
            State::OperationEnabled if self.mode == ModeOfOperation::CyclicSynchronousVelocity => {
                self.applied_target_rad_s
            }
            State::QuickStopActive | State::FaultReactionActive => self.stop_demand_rad_s,
            _ => 0.0,
        }
    }

    /// Power-on and time-driven behaviour: boot-up, heartbeats, consumer expiry, stop ramps.
    pub fn tick(&mut self, now: Duration, dt_s: f64, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        if !self.boot_sent {
            out.push_back(
                RobotMessage::Heartbeat(HeartbeatFrame { node: self.node, state: NmtState::Initialising }).encode(),
            );
            self.boot_sent = true;
            self.nmt = NmtState::PreOperational;
            self.state = State::SwitchOnDisabled; // transition 1 after self-test
        }
        if self.producer_time_ms > 0 && now >= self.next_heartbeat && !self.heartbeat_muted {
            out.push_back(RobotMessage::Heartbeat(HeartbeatFrame { node: self.node, state: self.nmt }).encode());
            self.next_heartbeat = now + Duration::from_millis(u64::from(self.producer_time_ms));
        }
        if let Some(consumer) = self.consumer.as_mut()
            && consumer.poll_expiry(now)
        {
            self.connection_lost(actual_rad_s, out);
        }
        if self.state.is_stopping() {
            let step = self.quick_stop_decel_rad_s2 * dt_s;
            self.stop_demand_rad_s -= self.stop_demand_rad_s.clamp(-step, step);
            if self.stop_demand_rad_s == 0.0 && actual_rad_s.abs() < STANDSTILL_RAD_S {
                self.state = self.state.on_stop_complete(self.quick_stop);
            }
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
        out.push_back(
            RobotMessage::Emcy(EmcyFrame { node: self.node, error_code, error_register: 0x01, manufacturer: [0; 5] })
                .encode(),
        );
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
            RobotMessage::Emcy(EmcyFrame {
                node: self.node,
                error_code: codes::HEARTBEAT_LOST,
                error_register: 0x11,
                manufacturer: [0; 5],
            })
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
                self.abort_connection = AbortConnectionOption::default();
            }
            NmtCommand::ResetCommunication
            | NmtCommand::StartRemoteNode
            | NmtCommand::StopRemoteNode
            | NmtCommand::EnterPreOperational => {}
        }
        if self.nmt == NmtState::Initialising {
            // Reset: announce boot-up again on the next tick.
            self.boot_sent = false;
            self.consumer = None;
            self.producer_time_ms = 0;
        }
    }

    /// A heartbeat on the bus, for its consumer (it watches the controller's).
    pub fn on_heartbeat(&mut self, heartbeat: HeartbeatFrame, now: Duration) {
        if let Some(consumer) = self.consumer.as_mut() {
            consumer.record(heartbeat, now);
        }
    }

    /// Controlword acts now; the target waits for SYNC.
    pub fn on_command(&mut self, command: DriveCommand, actual_rad_s: f64, out: &mut VecDeque<Frame>) {
        if !self.nmt.pdo_allowed() {
            return;
        }
        self.apply_controlword(command.controlword, actual_rad_s, out);
        self.latched_target_rad_s = command.target_velocity_rad_s;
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
                RobotMessage::Emcy(EmcyFrame {
                    node: self.node,
                    error_code: codes::NO_ERROR,
                    error_register: 0,
                    manufacturer: [0; 5],
                })
                .encode(),
            );
        }
        if self.state == State::OperationEnabled && before != State::OperationEnabled {
            // Enabling must not jump to a stale target.
            self.applied_target_rad_s = actual_rad_s;
        }
    }

    /// SYNC: apply the latched target, then send TPDO1 and TPDO2 sampled now.
    pub fn on_sync(&mut self, reading: WheelReading, out: &mut VecDeque<Frame>) {
        let reading = match self.stuck_angle_rad {
            // A stuck encoder: the drive sees its wheel stand still where it stuck.
            Some(angle_rad) => WheelReading { speed_rad_s: 0.0, angle_rad, ..reading },
            None => reading,
        };
        self.last_reading = Some(reading);
        let actual_rad_s = reading.speed_rad_s;
        if !self.nmt.pdo_allowed() {
            return;
        }
        if self.state == State::OperationEnabled {
            self.applied_target_rad_s = self.latched_target_rad_s;
        }
        let mut flags = Statusword::REMOTE;
        if matches!(
            self.state,
            State::ReadyToSwitchOn | State::SwitchedOn | State::OperationEnabled | State::QuickStopActive
        ) {
            flags |= Statusword::VOLTAGE_ENABLED;
        }
        if (self.demand_rad_s() - actual_rad_s).abs() < TARGET_WINDOW_RAD_S {
            flags |= Statusword::TARGET_REACHED;
        }
        out.push_back(
            RobotMessage::DriveStatus(DriveStatus {
                wheel: self.wheel,
                statusword: Statusword::new(self.state, flags),
                velocity_actual_rad_s: actual_rad_s,
            })
            .encode(),
        );
        // The encoder counter wraps like a real one: truncation of the i64 count is modular.
        let position_actual_urad = round_to_i64(reading.angle_rad * POSITION_COUNTS_PER_RAD) as i32;
        let torque = to_counts(reading.torque_permille, 1.0, i64::from(i16::MIN), i64::from(i16::MAX)) as i16;
        out.push_back(
            RobotMessage::DrivePosition(DrivePosition {
                wheel: self.wheel,
                position_actual_urad,
                torque_actual_permille: torque,
            })
            .encode(),
        );
    }

    /// Serve an expedited SDO request addressed to this node. A controlword written by SDO
    /// acts at once, as one from RPDO1 does.
    pub fn on_sdo(&mut self, request: SdoRequest, actual_rad_s: f64, out: &mut VecDeque<Frame>) -> SdoResponse {
        match request {
            SdoRequest::Download { address, value, len }
                if address == (ObjectAddress { index: objects::CONTROLWORD, sub: 0 }) =>
            {
                if len != 2 {
                    return SdoResponse::Abort { address, code: abort::LENGTH_MISMATCH };
                }
                self.apply_controlword(Controlword(value as u16), actual_rad_s, out);
                SdoResponse::DownloadDone { address }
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
        match (address.index, address.sub) {
            (objects::MODES_OF_OPERATION, 0) => {
                expect_len(1)?;
                self.mode = ModeOfOperation::from_code(value as u8 as i8);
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
            (objects::QUICK_STOP_DECELERATION, 0) => {
                expect_len(4)?;
                if value == 0 {
                    return Err(abort::VALUE_OUT_OF_RANGE);
                }
                self.quick_stop_decel_rad_s2 = f64::from(value) / 1000.0;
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
            (0x1000 | objects::STATUSWORD | objects::VELOCITY_ACTUAL | objects::POSITION_ACTUAL, 0) => {
                return Err(abort::READ_ONLY);
            }
            (index, sub) => {
                return Err(match drive_entry(index, sub) {
                    Some(_) => abort::READ_ONLY,
                    None if drive_entry(index, 0).is_some() => abort::SUB_INDEX_DOES_NOT_EXIST,
                    None => abort::OBJECT_DOES_NOT_EXIST,
                });
            }
        }
        Ok(())
    }

    fn read(&self, address: ObjectAddress) -> Result<(u32, u8), u32> {
        Ok(match (address.index, address.sub) {
            (objects::STATUSWORD, 0) => (u32::from(Statusword::new(self.state, 0).0), 2),
            (objects::MODES_OF_OPERATION_DISPLAY | objects::MODES_OF_OPERATION, 0) => {
                (u32::from(self.mode.code() as u8), 1)
            }
            (objects::QUICK_STOP_OPTION_CODE, 0) => (u32::from(self.quick_stop.code() as u16), 2),
            (objects::ABORT_CONNECTION_OPTION_CODE, 0) => (u32::from(self.abort_connection.code() as u16), 2),
            (objects::QUICK_STOP_DECELERATION, 0) => ((self.quick_stop_decel_rad_s2 * 1000.0).round() as u32, 4),
            (objects::ERROR_CODE, 0) => (u32::from(self.error_code), 2),
            (PRODUCER_TIME_INDEX, 0) => (u32::from(self.producer_time_ms), 2),
            (CONSUMER_TIME_INDEX, 0) => (1, 1),
            (CONSUMER_TIME_INDEX, 1) => (self.consumer.map_or(0, |c| c.entry().to_u32()), 4),
            // CiA 301 §7.5.2.2: bit 0 = generic error.
            (0x1001, 0) => (u32::from(self.state == State::Fault || self.state == State::FaultReactionActive), 1),
            (objects::CONTROLWORD, 0) => (u32::from(self.last_controlword.0), 2),
            (objects::TARGET_VELOCITY, 0) => (counts_i32(self.latched_target_rad_s, VELOCITY_COUNTS_PER_RAD_S), 4),
            (objects::VELOCITY_ACTUAL, 0) => {
                (counts_i32(self.last_reading.map_or(0.0, |r| r.speed_rad_s), VELOCITY_COUNTS_PER_RAD_S), 4)
            }
            (objects::POSITION_ACTUAL, 0) => {
                (counts_i32(self.last_reading.map_or(0.0, |r| r.angle_rad), POSITION_COUNTS_PER_RAD), 4)
            }
            (objects::TORQUE_ACTUAL, 0) => {
                (counts_i32(self.last_reading.map_or(0.0, |r| r.torque_permille), 1.0) & 0xFFFF, 2)
            }
            // The rest (identity, PDO parameters) is constant: the dictionary's value.
            (index, sub) => {
                let entry = drive_entry(index, sub).ok_or(if drive_entry(index, 0).is_some() {
                    abort::SUB_INDEX_DOES_NOT_EXIST
                } else {
                    abort::OBJECT_DOES_NOT_EXIST
                })?;
                let value = entry.default.for_node(self.node.get()).ok_or(abort::OBJECT_DOES_NOT_EXIST)?;
                (value, entry.data_type.bytes())
            }
        })
    }
}

#[cfg(test)]
mod tests {
    const STILL: WheelReading = WheelReading { speed_rad_s: 0.0, angle_rad: 0.0, torque_permille: 0.0 };
    use super::*;
    use cmor_protocol::robot::CONTROLLER_NODE;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    fn operational_drive() -> (EmulatedDrive, VecDeque<Frame>) {
        let mut drive = EmulatedDrive::new(Wheel::FrontRight, DriveSettings::default());
        let mut out = VecDeque::new();
        drive.tick(MS(0), 0.0, 0.0, &mut out);
        let address = ObjectAddress { index: objects::MODES_OF_OPERATION, sub: 0 };
        assert_eq!(
            drive.on_sdo(SdoRequest::Download { address, value: 9, len: 1 }, 0.0, &mut VecDeque::new()),
            SdoResponse::DownloadDone { address }
        );
        drive.on_nmt(NmtCommand::StartRemoteNode, 0.0, &mut VecDeque::new());
        (drive, out)
    }

    fn command(drive: &mut EmulatedDrive, command: Command, target_rad_s: f64, out: &mut VecDeque<Frame>) {
        let message = DriveCommand {
            wheel: Wheel::FrontRight,
            controlword: Controlword::for_command(command),
            target_velocity_rad_s: target_rad_s,
        };
        drive.on_command(message, 0.0, out);
    }

    fn enable(drive: &mut EmulatedDrive, out: &mut VecDeque<Frame>) {
        for step in [Command::Shutdown, Command::SwitchOn, Command::EnableOperation] {
            command(drive, step, 0.0, out);
        }
        assert_eq!(drive.state(), State::OperationEnabled);
    }

    #[test]
    fn boot_up_is_sent_once_and_enters_pre_operational() {
        let mut drive = EmulatedDrive::new(Wheel::RearLeft, DriveSettings::default());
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
    fn pdos_are_ignored_before_nmt_start() {
        let mut drive = EmulatedDrive::new(Wheel::FrontRight, DriveSettings::default());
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
        let message = DriveCommand {
            wheel: Wheel::FrontRight,
            controlword: Controlword::for_command(Command::QuickStop),
            target_velocity_rad_s: 10.0,
        };
        drive.on_command(message, 10.0, &mut out);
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
        let response = drive.on_sdo(SdoRequest::Download { address, value, len }, 0.0, &mut VecDeque::new());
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
        let stop = DriveCommand {
            wheel: Wheel::FrontRight,
            controlword: Controlword::for_command(Command::QuickStop),
            target_velocity_rad_s: 0.0,
        };
        drive.on_command(stop, 10.0, &mut out);
        assert_eq!(drive.state(), State::OperationEnabled);
        // … the controlword written by SDO does.
        let address = ObjectAddress { index: objects::CONTROLWORD, sub: 0 };
        let word = u32::from(Controlword::for_command(Command::QuickStop).0);
        let response = drive.on_sdo(SdoRequest::Download { address, value: word, len: 2 }, 10.0, &mut out);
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
            drive.on_sdo(SdoRequest::Upload { address }, 0.0, &mut out),
            SdoResponse::Uploaded { address, value: 0, len: 2 }
        );
        let bad = drive.on_sdo(SdoRequest::Download { address, value: 7, len: 2 }, 0.0, &mut out);
        assert_eq!(bad, SdoResponse::Abort { address, code: abort::VALUE_OUT_OF_RANGE });
    }

    #[test]
    fn sdo_to_an_unknown_object_is_aborted() {
        let (mut drive, _) = operational_drive();
        let address = ObjectAddress { index: 0x2FFF, sub: 0 };
        assert_eq!(
            drive.on_sdo(SdoRequest::Upload { address }, 0.0, &mut VecDeque::new()),
            SdoResponse::Abort { address, code: abort::OBJECT_DOES_NOT_EXIST }
        );
        let address = ObjectAddress { index: objects::MODES_OF_OPERATION, sub: 0 };
        assert_eq!(
            drive.on_sdo(SdoRequest::Download { address, value: 9, len: 4 }, 0.0, &mut VecDeque::new()),
            SdoResponse::Abort { address, code: abort::LENGTH_MISMATCH }
        );
    }

    #[test]
    fn velocity_mode_other_than_csv_ignores_the_target() {
        let mut drive = EmulatedDrive::new(Wheel::FrontRight, DriveSettings::default());
        let mut out = VecDeque::new();
        drive.tick(MS(0), 0.0, 0.0, &mut out);
        drive.on_nmt(NmtCommand::StartRemoteNode, 0.0, &mut VecDeque::new());
        enable(&mut drive, &mut out);
        command(&mut drive, Command::EnableOperation, 5.0, &mut out);
        drive.on_sync(STILL, &mut out);
        assert_eq!(drive.demand_rad_s(), 0.0);
    }

    #[test]
    fn every_object_of_the_dictionary_is_served_with_its_width_and_constant_value() {
        use cmor_protocol::drive_dictionary::{Access, drive_objects};
        let mut drive = EmulatedDrive::new(Wheel::RearRight, DriveSettings::default());
        let node = drive.node().get();
        for entry in drive_objects().into_iter().flat_map(|o| o.entries) {
            let address = ObjectAddress { index: entry.index, sub: entry.sub };
            match drive.on_sdo(SdoRequest::Upload { address }, 0.0, &mut VecDeque::new()) {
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
                    matches!(written, SdoResponse::Abort { code: abort::READ_ONLY, .. }),
                    "{}: {written:?}",
                    entry.name
                );
            }
        }
        let missing = drive.on_sdo(
            SdoRequest::Upload { address: ObjectAddress { index: 0x1A01, sub: 7 } },
            0.0,
            &mut VecDeque::new(),
        );
        assert!(matches!(missing, SdoResponse::Abort { code: abort::SUB_INDEX_DOES_NOT_EXIST, .. }), "{missing:?}");
    }
}
