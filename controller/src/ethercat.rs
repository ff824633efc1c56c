//! The controller on EtherCAT: ethercrab's MainDevice beneath the fieldbus-independent core.
//!
//! Bring-up ([`EthercatController::bring_up`]) scans the segment, checks that it is the
//! robot's (nine SubDevices in chain order, ten with the gyro where `[network.nodes] gyro` says
//! the robot carries one, each with the identity of its role), writes each
//! drive's operating mode and its PDO mapping and assignment by CoE in PREOP (the vendor
//! default is not trusted, as on CAN), and requests OP without waiting for it, so the cyclic
//! exchange starts at once. Each cycle ([`EthercatController::cycle`]) is the core's cycle on
//! the inputs the last LRW brought (each drive's statusword, velocity and position, the
//! forces, the pose), its commands written into the outputs, then one LRW of the process image
//! that carries them: the timing of CAN, where the set-points computed on the TPDOs of the
//! last SYNC are applied at this cycle's SYNC.
//!
//! The working counter is the heartbeat: an LRW that does not come back, or comes back short
//! of every SubDevice's count, on [`MAX_SHORT_CYCLES`] cycles in a row, a SubDevice that
//! leaves OP, or one that does not reach it in time, is a safe stop, as a lost CANopen node
//! is. The drives beyond a cable break do not hear the quick stop; their SyncManager
//! watchdogs and abort connection option stop them.
//!
//! Chain positions (the `node` of a stop reason on EtherCAT is the position plus one): the
//! drives FL, FR, RR, RL at 0–3, their force sensors at 4–7, the pose source at 8, the gyro at 9.

use std::time::Duration;

use cmor_config_file::ConfigError;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia402::{ModeOfOperation, Statusword, objects};
use cmor_protocol::robot::{MAGNET_GROUPS, Wheel};
use cmor_protocol::sensor_dictionary::{FORCE_SENSOR_PRODUCT_CODE, GYRO_PRODUCT_CODE, POSE_SOURCE_PRODUCT_CODE};
use cmor_protocol::units::DriveUnits;
use ethercrab::subdevice_group::{DcConfiguration, HasDc, Op, PreOp};
use ethercrab::{DcSync, DefaultLock, MainDevice, SubDeviceGroup, SubDeviceState};

use crate::config::ControllerConfig;
use crate::core::{ControlCore, ControllerCounters, DeviceIds, Phase, Telemetry};
use crate::pose::Pose;
use crate::stop_reason::StopReason;

/// The most SubDevices a segment may have.
pub const MAX_SUB_DEVICES: usize = 16;
/// The largest process image, in bytes.
pub const MAX_PDI_BYTES: usize = 256;
/// The robot's segment in PREOP, as ethercrab's scan leaves it.
pub type PreOpGroup = SubDeviceGroup<MAX_SUB_DEVICES, MAX_PDI_BYTES, DefaultLock, PreOp>;
/// The robot's segment with OP requested and its distributed clocks set up: the cyclic
/// exchange runs.
pub type OpGroup = SubDeviceGroup<MAX_SUB_DEVICES, MAX_PDI_BYTES, DefaultLock, Op, HasDc>;

/// How long after the DC set-up the first SYNC0 fires (bring-up's SAFE-OP and OP requests
/// come first; the drives are not enabled before it).
const SYNC0_START_DELAY: Duration = Duration::from_millis(100);

/// Consecutive cycles with a short (or no) working counter before the safe stop: one lost
/// frame is tolerated, as EtherCAT masters commonly do; three in a row are 3 ms at the
/// paper's 1 kHz, far less than the drives' 100 ms watchdog.
pub const MAX_SHORT_CYCLES: u32 = 3;

const DRIVES: usize = 4;
const FIRST_FORCE_SENSOR: usize = 4;
const POSE_SOURCE: usize = 8;
/// The gyro, where the robot has one: after the pose source.
const GYRO: usize = 9;

/// The SubDevices of the robot's segment: nine, ten with the gyro.
fn sub_devices(with_gyro: bool) -> usize {
    POSE_SOURCE + 1 + usize::from(with_gyro)
}

/// An LRW counts 3 at a SubDevice it reads and writes (the drives), 1 where it only reads.
fn expected_working_counter(with_gyro: bool) -> u16 {
    (3 * DRIVES + (sub_devices(with_gyro) - DRIVES)) as u16
}

/// The drives' RxPDO (0x1600): controlword, target velocity.
const DRIVE_RX_MAPPING: [u32; 2] = [0x6040_0010, 0x60FF_0020];
/// The drives' TxPDO (0x1A00): statusword, velocity actual, position actual, torque actual.
const DRIVE_TX_MAPPING: [u32; 4] = [0x6041_0010, 0x606C_0020, 0x6064_0020, 0x6077_0010];

/// Why the segment could not be brought up; each names the SubDevice (chain position and
/// name) and what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum EthercatError {
    /// ethercrab's scan of the segment failed.
    #[error("EtherCAT scan: {0}")]
    Scan(ethercrab::error::Error),
    /// The segment does not hold the robot's nine SubDevices (ten with the gyro).
    #[error("EtherCAT segment has {found} SubDevices, the robot has {expected}")]
    SubDeviceCount {
        /// How many answered.
        found: usize,
        /// How many the robot has.
        expected: usize,
    },
    /// A SubDevice is not the one its position needs.
    #[error(
        "EtherCAT SubDevice {position} ({name}): vendor 0x{found_vendor:08X} product 0x{found_product:08X} revision 0x{found_revision:08X}, expected a {role} (vendor {expected_vendor:08X?}, product {expected_product:08X?}, revision {expected_revision:08X?})"
    )]
    Identity {
        /// Chain position.
        position: usize,
        /// Its SII name.
        name: String,
        /// What it should be.
        role: &'static str,
        /// Its identity.
        found_vendor: u32,
        /// (See `found_vendor`.)
        found_product: u32,
        /// (See `found_vendor`.)
        found_revision: u32,
        /// What the description asks for; `None` = not checked.
        expected_vendor: Option<u32>,
        /// (See `expected_vendor`.)
        expected_product: Option<u32>,
        /// (See `expected_vendor`.)
        expected_revision: Option<u32>,
    },
    /// A CoE access of the configuration failed.
    #[error("EtherCAT SubDevice {position} ({name}): CoE 0x{index:04X}:{sub:02X}: {source}")]
    Coe {
        /// Chain position.
        position: usize,
        /// Its SII name.
        name: String,
        /// The object.
        index: u16,
        /// Its sub-index.
        sub: u8,
        /// ethercrab's error (an SDO abort names its code).
        source: ethercrab::error::Error,
    },
    /// A drive did not take cyclic synchronous velocity.
    #[error("EtherCAT SubDevice {position} ({name}): 0x6061 shows mode {found} after 0x6060 = 9 (CSV)")]
    Mode {
        /// Chain position.
        position: usize,
        /// Its SII name.
        name: String,
        /// What 0x6061 shows.
        found: i8,
    },
    /// A state transition failed.
    #[error("EtherCAT segment to {to}: {source}")]
    Transition {
        /// The state asked for.
        to: &'static str,
        /// ethercrab's error.
        source: ethercrab::error::Error,
    },
}

/// The EtherCAT link's own counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct EthercatCounters {
    /// Cycles whose LRW came back with every SubDevice's count.
    pub good_cycles: u64,
    /// Cycles whose LRW came back short.
    pub short_wkc_cycles: u64,
    /// Cycles whose LRW did not come back (ethercrab's timeout).
    pub lost_cycles: u64,
}

/// What the last complete LRW brought, decoded into the controller's units: the process
/// data as signals, for a recording.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EthercatInputs {
    /// Each drive's statusword, in wheel order.
    pub statuswords: [u16; 4],
    /// Each drive's velocity actual at the wheel.
    pub velocity_rad_s: [f64; 4],
    /// Each drive's position actual, in its counts.
    pub position_counts: [i32; 4],
    /// Each drive's torque actual, per mille of its rated torque.
    pub torque_permille: [i16; 4],
    /// Each wheel's magnet-group forces.
    pub group_forces_n: [[f64; MAGNET_GROUPS]; 4],
}

/// The controller as an EtherCAT MainDevice (see the module's documentation).
#[derive(Debug)]
pub struct EthercatController {
    core: ControlCore,
    config: ControllerConfig,
    units: DriveUnits,
    /// When the last complete LRW passed (its inputs sampled).
    last_lrw_at: Option<Duration>,
    /// Since when OP is requested (the first cycle).
    op_requested_at: Option<Duration>,
    /// Short or missing working counters in a row.
    short_in_a_row: u32,
    /// The pose source's sequence at the last fix taken; a new fix is one that changes it.
    last_pose_sequence: Option<u16>,
    counters: EthercatCounters,
    inputs: EthercatInputs,
    /// How far the last LRW met the distributed clock from where it should (the frame
    /// `sync0_after_frame_us` before SYNC0): positive, the frame was late.
    sync0_phase_error_ns: Option<i64>,
}

impl EthercatController {
    /// A controller for `config`, before bring-up; the error names the key that cannot be used.
    pub fn new(config: ControllerConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let units = config
            .network
            .drives
            .units
            .drive_units()
            .map_err(|reason| ConfigError::new("network.drives.units", reason))?;
        let node = |position: usize| NodeId::new(position as u8 + 1).expect("positions 0-8 are node numbers 1-9");
        let ids = DeviceIds {
            drives: std::array::from_fn(node),
            force_sensors: std::array::from_fn(|i| node(FIRST_FORCE_SENSOR + i)),
        };
        Ok(Self {
            core: ControlCore::new(config.clone(), ids, units.position_counts_per_rad),
            config,
            units,
            op_requested_at: None,
            last_lrw_at: None,
            short_in_a_row: 0,
            last_pose_sequence: None,
            counters: EthercatCounters::default(),
            inputs: EthercatInputs::default(),
            sync0_phase_error_ns: None,
        })
    }

    /// How much later than it should the last cycle's LRW met the distributed clock, in ns
    /// (negative: earlier): the loop that runs the cycles moves its next deadline back by it,
    /// so that the drives' SYNC0 stays `sync0_after_frame_us` after the LRW. `None` before
    /// the first LRW came back.
    pub fn sync0_phase_error_ns(&self) -> Option<i64> {
        self.sync0_phase_error_ns
    }

    /// Whether the robot's network has a gyro (then the segment's last SubDevice).
    fn with_gyro(&self) -> bool {
        self.config.network.nodes.gyro.is_some()
    }

    /// Where start-up and tracking are.
    pub fn phase(&self) -> Phase {
        self.core.phase()
    }

    /// The last cycle's state.
    pub fn telemetry(&self) -> &Telemetry {
        self.core.telemetry()
    }

    /// The run's counters so far.
    pub fn counters(&self) -> ControllerCounters {
        self.core.counters()
    }

    /// The link's counters so far.
    pub fn link_counters(&self) -> EthercatCounters {
        self.counters
    }

    /// What the last complete LRW brought.
    pub fn last_inputs(&self) -> &EthercatInputs {
        &self.inputs
    }

    /// Stop as on any fault: quick stop commanded to every drive from the next cycle on.
    pub fn request_stop(&mut self) {
        self.core.safe_stop(StopReason::Requested);
    }

    /// Scans the segment (ethercrab's `init_single_group`, with `clock` its time in ns for
    /// the distributed clocks), checks it, configures the drives in PREOP, sets up the
    /// distributed clocks (SYNC0 on the drives at the control period, with
    /// `[network.ethercat] dc_sync0`), reaches SAFEOP and requests OP.
    pub async fn bring_up(
        &mut self,
        main_device: &MainDevice<'_>,
        clock: impl Fn() -> u64 + Copy,
    ) -> Result<OpGroup, EthercatError> {
        let mut group: PreOpGroup = main_device.init_single_group(clock).await.map_err(EthercatError::Scan)?;
        let expected = sub_devices(self.with_gyro());
        if group.len() != expected {
            return Err(EthercatError::SubDeviceCount { found: group.len(), expected });
        }
        let drive_identity = self.config.network.drives.identity;
        for (position, sub_device) in group.iter(main_device).enumerate() {
            let (role, vendor, product, revision) = match position {
                0..DRIVES => {
                    ("wheel drive", drive_identity.vendor_id, drive_identity.product_code, drive_identity.revision)
                }
                POSE_SOURCE => ("pose source", None, Some(POSE_SOURCE_PRODUCT_CODE), None),
                GYRO => ("yaw-rate gyro", None, Some(GYRO_PRODUCT_CODE), None),
                _ => ("magnet force sensor", None, Some(FORCE_SENSOR_PRODUCT_CODE), None),
            };
            let found = sub_device.identity();
            let differs = |expected: Option<u32>, found: u32| expected.is_some_and(|e| e != found);
            if differs(vendor, found.vendor_id)
                || differs(product, found.product_id)
                || differs(revision, found.revision)
            {
                return Err(EthercatError::Identity {
                    position,
                    name: sub_device.name().to_string(),
                    role,
                    found_vendor: found.vendor_id,
                    found_product: found.product_id,
                    found_revision: found.revision,
                    expected_vendor: vendor,
                    expected_product: product,
                    expected_revision: revision,
                });
            }
            if position < DRIVES {
                configure_drive(&sub_device, position).await?;
            }
        }
        let timing = self.config.network.ethercat;
        if timing.dc_sync0 {
            for mut drive in group.iter_mut(main_device).take(DRIVES) {
                drive.set_dc_sync(DcSync::Sync0);
            }
        }
        let period = self.config.period;
        let after = Duration::from_micros(u64::from(timing.sync0_after_frame_us));
        // ethercrab's cycle is `sync0_shift` after SYNC0: the frame goes that long after one
        // SYNC0, `after` before the next.
        let dc = DcConfiguration { start_delay: SYNC0_START_DELAY, sync0_period: period, sync0_shift: period - after };
        let group = group
            .into_pre_op_pdi(main_device)
            .await
            .map_err(|source| EthercatError::Transition { to: "PRE-OP with process data", source })?
            .configure_dc_sync(main_device, dc)
            .await
            .map_err(|source| EthercatError::Transition { to: "distributed clocks", source })?
            .into_safe_op(main_device)
            .await
            .map_err(|source| EthercatError::Transition { to: "SAFE-OP", source })?;
        group.request_into_op(main_device).await.map_err(|source| EthercatError::Transition { to: "OP", source })
    }

    /// One cycle at `now`: the core's cycle on the inputs of the last LRW, its commands into
    /// the outputs, then the LRW that carries them (the drives apply them as it passes, as
    /// they do at SYNC on CAN) and brings the inputs of the next cycle.
    pub async fn cycle(&mut self, main_device: &MainDevice<'_>, group: &OpGroup, now: Duration) {
        let requested_at = *self.op_requested_at.get_or_insert(now);
        // The inputs of the last LRW were sampled as it passed.
        self.core.begin_cycle(now, self.last_lrw_at);
        for output in self.core.run_cycle(now, true) {
            let target = self.units.velocity_counts(output.target_velocity_rad_s);
            if let Ok(drive) = group.subdevice(main_device, output.wheel.index()) {
                let mut outputs = drive.outputs_raw_mut();
                if outputs.len() >= 6 {
                    outputs[0..2].copy_from_slice(&output.controlword.0.to_le_bytes());
                    outputs[2..6].copy_from_slice(&target.to_le_bytes());
                }
            }
        }
        let response = group.tx_rx_dc(main_device).await;
        if let Ok(response) = &response {
            // Where in the SYNC0 period the frame passed the reference clock, against where it
            // should: `after` before the next SYNC0. Wrapped to ± half a period.
            let period_ns = self.config.period.as_nanos() as i64;
            let after_ns = i64::from(self.config.network.ethercat.sync0_after_frame_us) * 1000;
            let offset_ns = response.extra.cycle_start_offset.as_nanos() as i64;
            let error = (offset_ns - (period_ns - after_ns)).rem_euclid(period_ns);
            self.sync0_phase_error_ns = Some(if error > period_ns / 2 { error - period_ns } else { error });
        }
        let (complete, states) = match &response {
            Ok(response) => (
                response.working_counter == expected_working_counter(self.with_gyro()),
                Some(&response.subdevice_states),
            ),
            Err(_) => (false, None),
        };
        match (&response, complete) {
            (Ok(_), true) => {
                self.counters.good_cycles += 1;
                self.short_in_a_row = 0;
            }
            (Ok(_), false) => self.counters.short_wkc_cycles += 1,
            (Err(error), _) => {
                self.counters.lost_cycles += 1;
                // Why, once per run of lost cycles (a safe stop follows a third in a row).
                if self.short_in_a_row == 0 {
                    tracing::warn!(%error, lost = self.counters.lost_cycles, "the cycle's LRW did not come back");
                }
            }
        }
        if !complete {
            self.short_in_a_row += 1;
        }
        let all_in_op = states.is_some_and(|states| states.iter().all(|s| *s == SubDeviceState::Op));
        if complete && all_in_op {
            self.take_inputs(main_device, group, now);
            self.last_lrw_at = Some(now);
        }
        let phase = self.core.phase();
        if phase == Phase::Configuring {
            let waited = now.saturating_sub(requested_at);
            if complete && all_in_op {
                self.core.start_enabling(now);
            } else if waited > Duration::from_millis(u64::from(self.config.network.boot_timeout_ms)) {
                self.stop_on_state(main_device, group, states.map(|s| s.as_slice())).await;
            }
        } else if let Some(states) = states.filter(|states| states.iter().any(|s| left_op(*s))) {
            self.stop_on_state(main_device, group, Some(states)).await;
        }
        if self.short_in_a_row >= MAX_SHORT_CYCLES {
            let received = response.as_ref().map_or(0, |r| r.working_counter);
            self.core.safe_stop(StopReason::WorkingCounterShort {
                expected: expected_working_counter(self.with_gyro()),
                received,
                cycles: self.short_in_a_row,
            });
        }
    }

    /// A SubDevice not in OP: a safe stop naming the first one, with its AL status code.
    async fn stop_on_state(
        &mut self,
        main_device: &MainDevice<'_>,
        group: &OpGroup,
        states: Option<&[SubDeviceState]>,
    ) {
        // Once stopped, a SubDevice out of OP says nothing new.
        if matches!(self.core.phase(), Phase::SafeStop { .. }) {
            return;
        }
        let Some(position) = states.and_then(|states| states.iter().position(|s| *s != SubDeviceState::Op)) else {
            return;
        };
        let Ok(sub_device) = group.subdevice(main_device, position) else { return };
        let al_status_code = sub_device.register_read::<u16>(AL_STATUS_CODE).await.unwrap_or(0);
        let state = states.map_or(0, |s| u8::from(s[position]));
        tracing::warn!(position, name = sub_device.name(), state, al_status_code, "EtherCAT SubDevice not in OP");
        let node = position as u8 + 1;
        self.core.safe_stop(if self.core.phase() == Phase::Configuring {
            StopReason::SubDeviceRefusedOp { node, state, al_status_code }
        } else {
            StopReason::SubDeviceLeftOp { node, state, al_status_code }
        });
    }

    /// The inputs of a complete LRW to the core: drives, forces, a new pose fix.
    fn take_inputs(&mut self, main_device: &MainDevice<'_>, group: &OpGroup, now: Duration) {
        let input = |position: usize| group.subdevice(main_device, position).ok().map(|s| s.inputs_raw().to_vec());
        for wheel in Wheel::ALL {
            let Some(bytes) = input(wheel.index()).filter(|b| b.len() >= 12) else { continue };
            let statusword = Statusword(u16::from_le_bytes([bytes[0], bytes[1]]));
            let velocity = i32::from_le_bytes(bytes[2..6].try_into().expect("4 bytes"));
            let position = i32::from_le_bytes(bytes[6..10].try_into().expect("4 bytes"));
            let torque_permille = i16::from_le_bytes([bytes[10], bytes[11]]);
            let velocity_rad_s = self.units.velocity_rad_s(i64::from(velocity));
            self.core.on_drive_status(wheel, statusword, velocity_rad_s, now);
            self.core.on_drive_position(wheel, position, torque_permille);
            let i = wheel.index();
            self.inputs.statuswords[i] = statusword.0;
            self.inputs.velocity_rad_s[i] = velocity_rad_s;
            self.inputs.position_counts[i] = position;
            self.inputs.torque_permille[i] = torque_permille;
        }
        for wheel in Wheel::ALL {
            let Some(bytes) = input(FIRST_FORCE_SENSOR + wheel.index()).filter(|b| b.len() >= 2 * MAGNET_GROUPS) else {
                continue;
            };
            let forces_n =
                std::array::from_fn(|g| f64::from(i16::from_le_bytes([bytes[2 * g], bytes[2 * g + 1]])) / 10.0);
            self.core.on_forces(wheel, forces_n, now);
            self.inputs.group_forces_n[wheel.index()] = forces_n;
        }
        if let Some(bytes) = input(POSE_SOURCE).filter(|b| b.len() >= 16) {
            let sequence = u16::from_le_bytes([bytes[14], bytes[15]]);
            // The first sequence seen is the image's, whatever it held: a fix is one that
            // comes after it (at most one pose period late at start).
            if self.last_pose_sequence.replace(sequence).is_some_and(|last| last != sequence) {
                let micro =
                    |at: usize| f64::from(i32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"))) / 1e6;
                let age = Duration::from_micros(u64::from(u16::from_le_bytes([bytes[12], bytes[13]])) * 100);
                self.core.on_pose_fix(Pose::new(micro(0), micro(4), micro(8)), now.saturating_sub(age));
            }
        }
        if self.with_gyro()
            && let Some(bytes) = input(GYRO).filter(|b| b.len() >= 8)
        {
            let counts = |at: usize| i32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
            let rate_rad_s = f64::from(counts(0)) / cmor_protocol::robot::GYRO_RATE_COUNTS_PER_RAD_S;
            self.core.on_gyro_sample(rate_rad_s, counts(4));
        }
    }
}

/// A state read back that is not OP. A SubDevice the state check did not reach (behind a
/// cable break, its frame lost) reads as none: that is the working counter's to judge.
fn left_op(state: SubDeviceState) -> bool {
    !matches!(state, SubDeviceState::Op | SubDeviceState::None)
}

/// ETG.1000 AL status code register.
const AL_STATUS_CODE: u16 = 0x0134;

/// A drive in PREOP: cyclic synchronous velocity (checked in 0x6061), and the PDO mapping and
/// assignment the process image needs, written as ETG.1020 orders it (assignment count 0,
/// mapping count 0, entries, mapping count, assignment, assignment count).
async fn configure_drive(
    sub_device: &ethercrab::SubDeviceRef<'_, impl std::ops::Deref<Target = ethercrab::SubDevice>>,
    position: usize,
) -> Result<(), EthercatError> {
    let coe = |index: u16, sub: u8| {
        move |source| EthercatError::Coe { position, name: sub_device.name().to_string(), index, sub, source }
    };
    let mode = ModeOfOperation::CSV_CODE;
    sub_device.sdo_write(objects::MODES_OF_OPERATION, 0, mode).await.map_err(coe(objects::MODES_OF_OPERATION, 0))?;
    let shown: i8 = sub_device
        .sdo_read(objects::MODES_OF_OPERATION_DISPLAY, 0)
        .await
        .map_err(coe(objects::MODES_OF_OPERATION_DISPLAY, 0))?;
    if shown != mode {
        return Err(EthercatError::Mode { position, name: sub_device.name().to_string(), found: shown });
    }
    for (assign, pdo, mapping) in
        [(0x1C12u16, 0x1600u16, &DRIVE_RX_MAPPING[..]), (0x1C13, 0x1A00, &DRIVE_TX_MAPPING[..])]
    {
        sub_device.sdo_write(assign, 0, 0u8).await.map_err(coe(assign, 0))?;
        sub_device.sdo_write(pdo, 0, 0u8).await.map_err(coe(pdo, 0))?;
        for (i, entry) in mapping.iter().enumerate() {
            let sub = i as u8 + 1;
            sub_device.sdo_write(pdo, sub, *entry).await.map_err(coe(pdo, sub))?;
        }
        sub_device.sdo_write(pdo, 0, mapping.len() as u8).await.map_err(coe(pdo, 0))?;
        sub_device.sdo_write(assign, 1, pdo).await.map_err(coe(assign, 1))?;
        sub_device.sdo_write(assign, 0, 1u8).await.map_err(coe(assign, 0))?;
    }
    Ok(())
}
