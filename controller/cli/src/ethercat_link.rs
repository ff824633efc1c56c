//! `controller --ethercat IFACE`: the controller as ethercrab's MainDevice on a raw Ethernet
//! interface, in real time. ethercrab's link task (its raw socket) runs on a thread of its
//! own; the control loop runs on this thread on absolute deadlines, one cycle of
//! [`EthercatController::cycle`] (one LRW) per period.

use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::Context;
use cmor_controller::{ControllerConfig, CyclePhase, EthercatController, Phase};
use cmor_realtime::{AbsoluteClock, RealTimeOptions, TimingRecorder};
use ethercrab::std::{ethercat_now, tx_rx_task};
use ethercrab::{MainDevice, MainDeviceConfig, PduStorage, Timeouts};

use crate::{SIGNALLED, STOPPING_CYCLES};

/// A drive below this speed stands still.
const AT_REST_RAD_S: f64 = 0.01;
/// The longest the loop goes on after a stop, for the drives to come to rest.
const MAX_STOPPING: Duration = Duration::from_secs(2);

/// Frames in flight at once, and the largest (a full Ethernet frame and more).
static PDU_STORAGE: PduStorage<16, { PduStorage::element_size(1100) }> = PduStorage::new();

/// Brings the segment on `interface` up and runs the mission on it until a signal or the end
/// of `realtime`'s duration, then quick-stops the drives for a few cycles. The JSON summary:
/// timing, working counters, the end.
pub fn run(
    config: ControllerConfig,
    interface: &str,
    realtime: &RealTimeOptions,
    telemetry: bool,
) -> anyhow::Result<serde_json::Value> {
    let mut controller = EthercatController::new(config.clone()).context("the controller configuration")?;
    let (tx, rx, pdu_loop) = PDU_STORAGE.try_split().map_err(|()| anyhow::anyhow!("the PDU storage is split once"))?;
    let link = tx_rx_task(interface, tx, rx).with_context(|| format!("opening a raw socket on {interface}"))?;
    // The link thread stays at normal priority: ethercrab's socket and timers are woken by
    // async-io's reactor thread, which runs at normal priority, and a SCHED_FIFO link thread
    // waiting on it was measured to lose thousands of LRWs in 20 s on two cores.
    std::thread::Builder::new()
        .name("ethercat-link".into())
        .spawn(move || {
            let runtime = tokio::runtime::Builder::new_current_thread().build().expect("a tokio runtime");
            if let Err(error) = runtime.block_on(link) {
                tracing::error!(%error, "the EtherCAT link task ended");
            }
        })
        .context("starting the EtherCAT link thread")?;
    // ethercrab's 10 ms for an EEPROM read is one stall of a loaded machine (a bench VM, the
    // segment's process starting up): 100 ms, as SOEM allows its EEPROM reads more than 10.
    let timeouts = Timeouts { eeprom: Duration::from_millis(100), ..Timeouts::default() };
    let main_device = MainDevice::new(pdu_loop, timeouts, MainDeviceConfig::default());
    let runtime = tokio::runtime::Builder::new_current_thread().build().context("a tokio runtime")?;
    let group = runtime
        .block_on(controller.bring_up(&main_device, ethercat_now))
        .with_context(|| format!("bringing the EtherCAT segment on {interface} up"))?;
    tracing::info!(interface, "EtherCAT segment in SAFE-OP, OP requested; control loop starts");
    realtime.apply_to_this_thread();
    let period = config.period;
    let until = realtime.until();
    let clock = AbsoluteClock::start();
    let mut timing = TimingRecorder::new(period);
    let mut stopping_for: Option<u32> = None;
    let mut k: u64 = 0;
    let out = std::io::stdout();
    // The deadlines follow the drives' SYNC0 on the distributed clock: a quarter of each
    // cycle's phase error is taken out, so that one late frame does not move the loop.
    let mut phase = CyclePhase::default();
    let drives_at_rest = loop {
        k += 1;
        let deadline = phase.shifted(period * u32::try_from(k).unwrap_or(u32::MAX));
        clock.sleep_until(deadline);
        let started = clock.now();
        let over = until.is_some_and(|until| deadline >= until);
        if (SIGNALLED.load(Ordering::Relaxed) || over) && stopping_for.is_none() {
            controller.request_stop();
            stopping_for = Some(0);
        }
        runtime.block_on(controller.cycle(&main_device, &group, deadline));
        // A cycle that woke late says how late the loop was, not where the clocks are.
        let on_time = started.saturating_sub(deadline) < period / 4;
        if let Some(error_ns) = controller.sync0_phase_error_ns().filter(|_| on_time) {
            phase.correct(error_ns, 4, period);
        }
        timing.sent();
        timing.cycle(started.saturating_sub(deadline), clock.now().saturating_sub(started));
        if telemetry {
            use std::io::Write as _;
            let line = serde_json::json!({
                "at_monotonic_ns": cmor_realtime::monotonic_now().as_nanos() as u64,
                "telemetry": controller.telemetry(),
            });
            let _ = writeln!(out.lock(), "{line}");
        }
        // The drives ramp down under the quick stop while the link runs: the loop goes on until
        // they report standstill (or for at most MAX_STOPPING), so that the program does not
        // leave them to their watchdogs.
        if let Some(cycles) = &mut stopping_for {
            *cycles += 1;
            let at_rest = controller.last_inputs().velocity_rad_s.iter().all(|v| v.abs() < AT_REST_RAD_S);
            let stopping = period * *cycles;
            if (*cycles > STOPPING_CYCLES && at_rest) || stopping >= MAX_STOPPING {
                break at_rest.then_some(stopping);
            }
        }
    };
    let phase = match controller.phase() {
        Phase::SafeStop { reason } => format!("safe stop: {reason}"),
        other => format!("{other:?}"),
    };
    eprintln!("controller: ended in {phase}");
    let inputs = controller.last_inputs();
    Ok(serde_json::json!({
        "timing": timing.figures(clock.now()),
        "ethercat": controller.link_counters(),
        "counters": controller.counters(),
        "phase": phase,
        // From the stop to every drive reporting standstill; null when they did not in time.
        "drives_at_rest_after_s": drives_at_rest.map(|d: Duration| d.as_secs_f64()),
        "tracking_cycles": controller.counters().tracking_cycles,
        "last_statuswords": inputs.statuswords,
        "last_velocity_rad_s": inputs.velocity_rad_s,
        "telemetry": controller.telemetry(),
        "period_s": period.as_secs_f64(),
        "duration_s": clock.now().as_secs_f64(),
    }))
}
