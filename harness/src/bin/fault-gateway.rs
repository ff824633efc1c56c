//! `fault-gateway`: a fault insertion unit between two SocketCAN buses. Every frame from the
//! controller's side goes to the emulator's side and back through the robot-bus faults of a
//! scenario's timeline (loss, corruption, delay, duplication, reordering, bus-off, a babbling
//! node), on the wall clock from the gateway's start, or from the run's start where the harness
//! gives it (`--started-at-monotonic-ns`) — the real-time counterpart of what the lockstep runner
//! does between its two cores.
//!
//! ```sh
//! fault-gateway --controller-bus vcan0 --emulator-bus vcan2 --scenario scenarios/faults/frame-loss.toml
//! ```
//!
//! SIGINT/SIGTERM ends it and prints what the faults did on stdout as one JSON line
//! `{"bus_faults": {"to_emulator": …, "to_controller": …}}`.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use cmor_bus::{BusFaultCounts, BusFaults};
use cmor_bus::{Received, SocketCanPort};
use cmor_scenario as scenario;

#[derive(Debug, Parser)]
#[command(name = "fault-gateway", version, about = "Robot-bus faults between two SocketCAN buses")]
struct Cli {
    /// The bus the controller is on.
    #[arg(long, default_value = "vcan0")]
    controller_bus: String,
    /// The bus the drive emulator is on.
    #[arg(long, default_value = "vcan2")]
    emulator_bus: String,
    /// Scenario file (TOML): its bus faults, seed and control period are used.
    #[arg(long)]
    scenario: PathBuf,
    /// Which variant, by index, when the file has a sweep.
    #[arg(long, default_value_t = 0)]
    variant: usize,
    /// Stop after this long (default: until SIGINT/SIGTERM).
    #[arg(long)]
    duration_s: Option<f64>,
    /// The run's start on CLOCK_MONOTONIC (ns), from which the faults' times count (default:
    /// the gateway's own start). The harness gives its own: a fault's detection is measured on
    /// the run's clock, and a program spawned on a loaded machine starts late.
    #[arg(long)]
    started_at_monotonic_ns: Option<u64>,
}

/// The longest a receive waits with nothing held back; a frame ends the wait at once. Short
/// waits only when a delayed frame is due: a busy poll would starve a one-CPU guest.
const IDLE_WAIT: Duration = Duration::from_millis(5);
const MIN_WAIT: Duration = Duration::from_micros(100);
/// How long before the gateway's own start the run may have started: a typo'd or stale
/// `--started-at-monotonic-ns` is refused rather than firing every fault at once.
const MAX_START_AGO: Duration = Duration::from_secs(60);

/// Forward `from` → `to` through `faults` until `stop`; one direction of the gateway. The
/// direction that carries the babbling node sends its frames to both buses.
fn forward(
    from: &SocketCanPort,
    to: &SocketCanPort,
    mut faults: BusFaults,
    babbles: bool,
    period: Duration,
    start: Instant,
    stop: &AtomicBool,
) -> anyhow::Result<BusFaultCounts> {
    let mut out = Vec::new();
    let mut next_cycle = Duration::ZERO;
    while !stop.load(Ordering::SeqCst) {
        let now = start.elapsed();
        let mut until = faults.next_due(now).unwrap_or(now + IDLE_WAIT).min(now + IDLE_WAIT);
        if babbles {
            until = until.min(next_cycle);
        }
        let wait = until.saturating_sub(now).max(MIN_WAIT);
        let received = from.receive(wait).with_context(|| format!("receiving on {}", from.interface()))?;
        let now = start.elapsed();
        if let Some(Received::Data(frame)) = received {
            faults.pass(frame, (), now, &mut out);
        }
        faults.released(now, &mut out);
        for (frame, ()) in out.drain(..) {
            to.send(&frame).with_context(|| format!("sending on {}", to.interface()))?;
        }
        if babbles && now >= next_cycle {
            next_cycle = now + period;
            faults.babble(now, (), &mut out);
            for (frame, ()) in out.drain(..) {
                to.send(&frame).with_context(|| format!("sending on {}", to.interface()))?;
                from.send(&frame).with_context(|| format!("sending on {}", from.interface()))?;
            }
        }
    }
    Ok(faults.counts)
}

fn main() -> anyhow::Result<()> {
    cmor_realtime::init_logging();
    let cli = Cli::parse();
    // The faults' clock; refused before any bus is opened. The run's start is the faults' time
    // origin where it is given.
    let start = match cli.started_at_monotonic_ns {
        None => Instant::now(),
        Some(ns) => {
            let since = cmor_realtime::monotonic_now().checked_sub(Duration::from_nanos(ns));
            let Some(since) = since.filter(|since| *since < MAX_START_AGO) else {
                bail!("--started-at-monotonic-ns {ns}: not within the last {MAX_START_AGO:?} of CLOCK_MONOTONIC");
            };
            Instant::now().checked_sub(since).context("--started-at-monotonic-ns: before this clock's origin")?
        }
    };
    let variant = scenario::load_variant(&cli.scenario, cli.variant)?;
    let scenario = &variant.scenario;
    let bus_faults = scenario.bus_faults();
    let faults = |seed| BusFaults::new(&bus_faults, seed);
    let (Some(to_emulator), Some(to_controller)) = (faults(scenario.seed), faults(scenario.seed ^ 1)) else {
        bail!("{}: {} has no robot-bus faults for a gateway to apply", cli.scenario.display(), variant.name);
    };
    // One socket per bus, shared by both directions: a socket does not hear its own frames,
    // so nothing the gateway sends comes back to it.
    let controller_side = Arc::new(SocketCanPort::open(&cli.controller_bus)?);
    let emulator_side = Arc::new(SocketCanPort::open(&cli.emulator_bus)?);
    let stop = Arc::new(AtomicBool::new(false));
    let on_signal = Arc::clone(&stop);
    ctrlc::set_handler(move || on_signal.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    if let Some(seconds) = cli.duration_s {
        let timer = Arc::clone(&stop);
        std::thread::spawn(move || {
            std::thread::sleep(Duration::from_secs_f64(seconds.max(0.0)));
            timer.store(true, Ordering::SeqCst);
        });
    }
    let period = scenario.control_period();
    let (down, up) = std::thread::scope(|scope| {
        let down = scope.spawn(|| forward(&controller_side, &emulator_side, to_emulator, true, period, start, &stop));
        let up = scope.spawn(|| forward(&emulator_side, &controller_side, to_controller, false, period, start, &stop));
        (down.join(), up.join())
    });
    let counts = |joined: std::thread::Result<anyhow::Result<BusFaultCounts>>| {
        joined.unwrap_or_else(|_| Err(anyhow::anyhow!("a forwarding thread panicked")))
    };
    let (down, up) = (counts(down)?, counts(up)?);
    println!("{}", serde_json::json!({ "bus_faults": { "to_emulator": down, "to_controller": up } }));
    Ok(())
}
