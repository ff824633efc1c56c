//! The robot's hardware on EtherCAT: the segment of SubDevices (`cmor_ethercat::robot`) over
//! the same plant, force sensors, pose source and gyro (where `nodes.gyro` has one) as on CAN. Each frame that passes advances
//! the plant to its time with the set-points the drives hold, then brings every SubDevice's
//! inputs up to date, then passes round the segment.
//!
//! The configuration's `segment_faults` act on the segment (cable breaks, lost and corrupted
//! frames, SubDevices leaving OP or refusing it, watchdog expiry, a silent mailbox, a drive
//! fault with its CoE emergency where `[ethercat] coe_emergencies` is on); its node
//! faults are CANopen's and do not apply here. What CAN's emulated drive adds and this one does
//! not yet: quick-stop and fault ramps (a drive out of *operation enabled* demands zero at
//! once).

use std::time::Duration;

use cmor_ethercat::robot::{self, Cia402Drive, SensorInputs, application_as};
use cmor_ethercat::{EthercatError, Passage, Segment};
use cmor_noise::NoiseSource;
use cmor_protocol::cia402::objects;
use cmor_protocol::robot::{Side, Wheel};
use cmor_protocol::units::DriveUnits;

use crate::drive::MAX_WHEEL_SPEED_RAD_S;
use crate::emulator::{EmulatorConfig, EmulatorConfigError, FORCE_NOISE_STREAM, GYRO_NOISE_STREAM, POSE_NOISE_STREAM};
use crate::force_sensor::ForceSensor;
use crate::gyro::Gyro;
use crate::injection::{PoseFaults, WheelFaults};
use crate::plant_model::Plant;
use crate::pose_sensor::PoseSensor;
use crate::slip::slip_parameter;

/// Chain positions of the segment (`cmor_ethercat::robot::robot_sub_devices`).
const FIRST_FORCE_SENSOR: usize = 4;
const POSE_SOURCE: usize = 8;

/// `[ethercat]`: how the segment's SubDevices are built.
///
/// ```toml
/// [ethercat]
/// drive_mailbox_bytes = 32
/// coe_emergencies = true
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct EthercatSettings {
    /// Each drive's mailbox, each way (32–128 bytes): small ones make values longer than a
    /// mailbox go by segmented SDO transfer, as on drives with small mailboxes.
    pub drive_mailbox_bytes: u16,
    /// Whether the drives signal CoE emergencies in their mailboxes (a fault, its reset), as
    /// real drives do. Off by default: ethercrab 0.7.1 — the controller's MainDevice — panics
    /// on one; SOEM files them as the SubDevice's emergency errors (pysoem's emergency
    /// callbacks). The fault shows in the statusword and 0x603F either way.
    pub coe_emergencies: bool,
}

impl Default for EthercatSettings {
    fn default() -> Self {
        Self { drive_mailbox_bytes: robot::DRIVE_MAILBOX_BYTES, coe_emergencies: false }
    }
}

impl EthercatSettings {
    /// Checks the settings, naming the key.
    pub fn validate(&self) -> Result<(), cmor_config_file::ConfigError> {
        let range = robot::MIN_DRIVE_MAILBOX_BYTES..=robot::DRIVE_MAILBOX_BYTES;
        if range.contains(&self.drive_mailbox_bytes) {
            Ok(())
        } else {
            let reason = format!("{} bytes is outside {}..={}", self.drive_mailbox_bytes, range.start(), range.end());
            Err(cmor_config_file::ConfigError::new("drive_mailbox_bytes", reason))
        }
    }
}

/// The segment and the plant behind it.
pub struct EthercatHardware {
    segment: Segment,
    plant: Plant,
    units: DriveUnits,
    force_sensors: [ForceSensor; 4],
    pose_sensor: PoseSensor,
    pose_sequence: u16,
    /// The gyro behind the SubDevice at `robot::GYRO_POSITION`, where the robot has one.
    gyro: Option<Gyro>,
    config: EmulatorConfig,
    /// Where the plant has been integrated to (a whole number of `max_substep`s).
    plant_time: Duration,
}

impl std::fmt::Debug for EthercatHardware {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EthercatHardware").field("segment", &self.segment).finish()
    }
}

fn saturate_i16(value: f64) -> i16 {
    value.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

fn saturate_i32(value: f64) -> i32 {
    value.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

impl EthercatHardware {
    /// The hardware `config` describes, its drives in CMo-R units.
    pub fn new(config: EmulatorConfig) -> Result<Self, EmulatorConfigError> {
        let plant =
            Plant::new(&config.plant, config.geometry, config.initial_pose).map_err(EmulatorConfigError::Plant)?;
        let units = cmor_protocol::drive_profile::DriveProfile::Cmor
            .facts()
            .units
            .drive_units()
            .expect("the CMo-R profile's units are valid");
        let with_gyro = config.nodes.gyro.is_some();
        let mut segment = Segment::new(robot::robot_sub_devices_with(config.ethercat.drive_mailbox_bytes, with_gyro))
            .with_faults(config.segment_faults.clone(), config.seed)?
            .with_coe_emergencies(config.ethercat.coe_emergencies);
        // The drives' decelerations at power-on are the configured ones, as on CAN.
        let decel = units.acceleration_counts(config.drive.quick_stop_decel_rad_s2);
        for drive in &mut segment.sub_devices_mut()[..FIRST_FORCE_SENSOR] {
            for index in [objects::QUICK_STOP_DECELERATION, objects::PROFILE_DECELERATION] {
                drive.dictionary_mut().set(index, 0, &decel.to_le_bytes());
            }
        }
        Ok(Self {
            segment,
            plant,
            units,
            force_sensors: std::array::from_fn(|i| {
                ForceSensor::new(config.force_sensor, NoiseSource::new(config.seed, FORCE_NOISE_STREAM + i as u64))
            }),
            pose_sensor: PoseSensor::new(config.pose_sensor, NoiseSource::new(config.seed, POSE_NOISE_STREAM)),
            pose_sequence: 0,
            gyro: with_gyro.then(|| Gyro::new(config.gyro, NoiseSource::new(config.seed, GYRO_NOISE_STREAM))),
            config,
            plant_time: Duration::ZERO,
        })
    }

    /// The segment.
    pub fn segment(&self) -> &Segment {
        &self.segment
    }

    /// (See [`Self::segment`].)
    pub fn segment_mut(&mut self) -> &mut Segment {
        &mut self.segment
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    fn demands_rad_s(&mut self) -> [f64; 4] {
        let units = self.units;
        std::array::from_fn(|i| {
            let application = self.segment.sub_devices_mut()[i].application_mut();
            let counts = application_as::<Cia402Drive>(application).map_or(0, |drive| drive.demand());
            units.velocity_rad_s(i64::from(counts)).clamp(-MAX_WHEEL_SPEED_RAD_S, MAX_WHEEL_SPEED_RAD_S)
        })
    }

    /// Advances the plant to `now` on the drives' set-points, in whole steps of
    /// `max_substep` on a grid from time 0, and the segment's own time with it (its watchdogs,
    /// SYNC0, the drives' stop ramps), so that time without frames — a MainDevice gone
    /// quiet, a cable cut before the drives — passes as it does on the robot. The grid makes
    /// the result independent of how often this is called: a capture replays to the same
    /// bytes whether or not the live run was advanced between frames.
    pub fn advance(&mut self, now: Duration) {
        self.advance_to(now, false);
    }

    /// The plant through every grid point up to `now` and, with `exact` (a frame arrives at
    /// `now`), on to `now` itself: the frame reads the plant as it is then, and outputs it
    /// applies act from then on. The steps end at grid points and frame times only, so the
    /// result does not depend on how often time was advanced between frames.
    fn advance_to(&mut self, now: Duration, exact: bool) {
        let step = self.config.max_substep;
        let ns = |t: Duration| u64::try_from(t.as_nanos()).unwrap_or(u64::MAX);
        let step_ns = step.as_nanos().max(1);
        loop {
            let t = self.plant_time;
            let next_grid =
                Duration::from_nanos(u64::try_from((t.as_nanos() / step_ns + 1) * step_ns).unwrap_or(u64::MAX));
            let end = match (next_grid <= now, exact && t < now) {
                (true, _) => next_grid,
                (false, true) => now,
                (false, false) => break,
            };
            self.segment.tick(ns(t));
            // A SYNC0 inside the step: the drives apply their new set-points there, so the
            // plant runs to it on the old ones and from it on the new.
            let mut from = t;
            while let Some(sync0) =
                self.segment.next_sync0_ns().map(Duration::from_nanos).filter(|s| *s > from && *s < end)
            {
                self.step_plant(from, sync0 - from);
                self.segment.tick(ns(sync0));
                from = sync0;
            }
            self.step_plant(from, end - from);
            self.plant_time = end;
            self.update_drive_actuals();
        }
    }

    /// The plant from `t` for `h` on the drives' set-points now.
    fn step_plant(&mut self, t: Duration, h: Duration) {
        let demand = self.demands_rad_s();
        let (t_s, h_s) = (t.as_secs_f64(), h.as_secs_f64());
        let p = |side| slip_parameter(self.config.slip.ratio(side, t_s + 0.5 * h_s));
        let (p_right, p_left) = (p(Side::Right), p(Side::Left));
        self.plant.step(demand, p_right, p_left, t_s, h_s);
    }

    /// The ground truth as of the plant's time, as the test bus carries it on CAN.
    pub fn truth_messages(&self) -> Vec<cmor_protocol::test_bus::TestMessage> {
        let t_s = self.plant_time.as_secs_f64();
        self.plant.truth_messages(|side| {
            self.plant.emergent_slip_ratio(side).unwrap_or_else(|| self.config.slip.ratio(side, t_s))
        })
    }

    /// The drives' measured values, from the plant.
    fn update_drive_actuals(&mut self) {
        let rated_accel = self.config.drive.rated_accel_rad_s2;
        for (i, wheel) in Wheel::ALL.into_iter().enumerate() {
            let reading = self.plant.reading(wheel, rated_accel);
            let velocity = self.units.velocity_counts(reading.speed_rad_s);
            let position = self.units.position_counts(reading.angle_rad);
            let torque = saturate_i16(reading.torque_permille);
            if let Some(drive) = application_as::<Cia402Drive>(self.segment.sub_devices_mut()[i].application_mut()) {
                drive.set_actual(velocity, position, torque);
            }
        }
    }

    fn update_inputs(&mut self, now: Duration) {
        for (i, wheel) in Wheel::ALL.into_iter().enumerate() {
            let forces = self.force_sensors[i].measure(self.plant.magnet_forces_n(wheel), &WheelFaults::default());
            let sensor = &mut self.segment.sub_devices_mut()[FIRST_FORCE_SENSOR + i];
            if let Some(inputs) = application_as::<SensorInputs>(sensor.application_mut()) {
                for (group, force_n) in forces.iter().enumerate() {
                    inputs.bytes[2 * group..2 * group + 2].copy_from_slice(&saturate_i16(force_n * 10.0).to_le_bytes());
                }
            }
        }
        self.pose_sensor.sample(now, self.plant.pose(), &PoseFaults::default());
        while let Some(fix) = self.pose_sensor.deliver(now) {
            let age_s = now.saturating_sub(fix.measured_at).as_secs_f64();
            let sensor = &mut self.segment.sub_devices_mut()[POSE_SOURCE];
            if let Some(inputs) = application_as::<SensorInputs>(sensor.application_mut()) {
                inputs.bytes[0..4].copy_from_slice(&saturate_i32(fix.pose.x_m * 1e6).to_le_bytes());
                inputs.bytes[4..8].copy_from_slice(&saturate_i32(fix.pose.y_m * 1e6).to_le_bytes());
                inputs.bytes[8..12].copy_from_slice(
                    &saturate_i32(cmor_protocol::counts::wrapped_angle_rad(fix.pose.heading_rad) * 1e6).to_le_bytes(),
                );
                inputs.bytes[12..14].copy_from_slice(&((age_s * 1e4).round().clamp(0.0, 65535.0) as u16).to_le_bytes());
                inputs.bytes[14..16].copy_from_slice(&self.pose_sequence.to_le_bytes());
            }
            self.pose_sequence = self.pose_sequence.wrapping_add(1);
        }
        // Sampled as the frame passes, as the drives' positions are.
        if let Some(gyro) = &mut self.gyro {
            // The segment takes no node faults (they are CANopen's): a fault-free gyro.
            let reading = gyro.sample(now, self.plant.pose().heading_rad, &Default::default());
            let sensor = &mut self.segment.sub_devices_mut()[robot::GYRO_POSITION];
            if let Some(inputs) = application_as::<SensorInputs>(sensor.application_mut()) {
                inputs.bytes[0..4].copy_from_slice(&saturate_i32(reading.rate_rad_s * 1e6).to_le_bytes());
                inputs.bytes[4..8].copy_from_slice(&reading.angle_counts.to_le_bytes());
            }
        }
    }

    /// Passes one frame that arrived at `now` round the segment, in place; whether it comes
    /// back.
    pub fn process(&mut self, frame: &mut [u8], now: Duration) -> Result<Passage, EthercatError> {
        self.advance_to(now, true);
        self.update_inputs(now);
        self.segment.process(frame, u64::try_from(now.as_nanos()).unwrap_or(u64::MAX))
    }
}
