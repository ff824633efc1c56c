//! `drive-emulator`: the robot's hardware on SocketCAN — four CiA 402 drives, the force
//! sensors and the pose source on the robot bus, the ground truth on the test bus — with the
//! plant, sensors, slip schedule and faults of an `emulator.toml` (see
//! `cmor_drive_emulator::EmulatorFile`; `harness run --bus` writes one per run), in real time.
//!
//! ```sh
//! drive-emulator --bus vcan0 --test-bus vcan1 --config emulator.toml
//! drive-emulator --ethercat veth1 --config emulator.toml    # the EtherCAT segment instead
//! ```
//!
//! With `--ethercat IFACE` the hardware is the robot's EtherCAT segment on raw Ethernet (four
//! CiA 402 drives with CoE, four force sensors, the pose source; see `cmor_ethercat::robot`),
//! answering every frame a MainDevice sends on that interface; it needs CAP_NET_RAW.
//!
//! SIGINT/SIGTERM ends it cleanly and prints its timing figures on stdout as one JSON line
//! `{"timing": …}`. Killed
//! outright, it simply falls silent, as powered-off hardware does.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use cmor_bus::SocketCanPort;
use cmor_drive_emulator::{Emulator, EmulatorCore, EmulatorFile, EthercatHardware};
use cmor_ethercat::Passage;
use cmor_ethercat::raw_socket::RawSocket;
use cmor_realtime::{BusPort, RealTimeOptions};
use cmor_recorder::pcapng::PcapngWriter;

#[derive(Debug, Parser)]
#[command(name = "drive-emulator", version, about = "CMo-R hardware emulated on SocketCAN: drives, sensors, plant")]
struct Cli {
    /// The robot bus (SocketCAN interface).
    #[arg(long, default_value = "vcan0")]
    bus: String,
    /// The test bus, for ground truth and plant commands.
    #[arg(long, default_value = "vcan1")]
    test_bus: String,
    /// Configuration file (TOML): `sync_period_s`, `seed`, `[plant]`, `[slip]`, `[pose_sensor]`,
    /// `[force_sensor]`, `[initial_pose]`, `[drive]`, `[[faults]]`.
    #[arg(long)]
    config: PathBuf,
    /// Be the robot's EtherCAT segment on this Ethernet interface instead of CANopen nodes on
    /// `--bus` (e.g. one end of a veth pair in a network namespace).
    #[arg(long, conflicts_with_all = ["bus", "test_bus"])]
    ethercat: Option<String>,
    /// With `--ethercat`: write every frame received and answered to this pcapng file (for
    /// Wireshark/tshark, and the replay tests).
    #[arg(long, requires = "ethercat")]
    capture: Option<PathBuf>,
    /// With `--ethercat`: print the plant's ground truth every `sync_period_s` on standard
    /// output, one JSON line each — `{"at_monotonic_ns": …, "truth": ["201#…", …]}`, the test
    /// bus's frames as candump text with the CLOCK_MONOTONIC time — for a harness to measure
    /// by (EtherCAT has no test bus).
    #[arg(long, requires = "ethercat")]
    truth: bool,
    /// With `--ethercat`: the segment's time 0 (its fault timeline's, the capture's) is this
    /// CLOCK_MONOTONIC reading, not this program's start — a harness's run clock, so that its
    /// faults and its measurements share one time base.
    #[arg(long, requires = "ethercat")]
    time_zero_monotonic_ns: Option<u64>,
    #[command(flatten)]
    realtime: RealTimeOptions,
}

fn main() -> anyhow::Result<()> {
    cmor_realtime::init_logging();
    let cli = Cli::parse();
    let config = EmulatorFile::load(&cli.config)?;
    let period = config.sync_period;
    if let Some(iface) = &cli.ethercat {
        let hardware = EthercatHardware::new(config).with_context(|| cli.config.display().to_string())?;
        let truth_every = cli.truth.then_some(period);
        let zero = cli.time_zero_monotonic_ns.map(Duration::from_nanos);
        return serve_ethercat(hardware, iface, cli.capture.as_deref(), truth_every, zero, &cli.realtime);
    }
    let emulator = Emulator::new(config).with_context(|| cli.config.display().to_string())?;
    let ports = [
        BusPort { port: Arc::new(SocketCanPort::open(&cli.bus)?) },
        BusPort { port: Arc::new(SocketCanPort::open(&cli.test_bus)?) },
    ];
    let stop = Arc::new(AtomicBool::new(false));
    let on_signal = Arc::clone(&stop);
    ctrlc::set_handler(move || on_signal.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    cli.realtime.apply_to_this_thread();
    let until = cli.realtime.until();
    let mut node = EmulatorCore::new(emulator);
    let figures = cmor_realtime::run(&mut node, &ports, period, &stop, until)?;
    let rpdo_to_applied = node.0.stats().rpdo_to_applied.percentiles();
    println!("{}", serde_json::json!({ "timing": figures, "rpdo_to_applied": rpdo_to_applied }));
    Ok(())
}

/// Answers every EtherCAT frame on `iface` until SIGINT/SIGTERM or `--duration-s`; prints the
/// frames answered, the time each took and the time it would take on the robot's wire (the
/// timing model), and the plant's truth at the end, as one JSON line; with `truth_every`, the
/// truth at that period as it goes.
fn serve_ethercat(
    mut hardware: EthercatHardware,
    iface: &str,
    capture: Option<&std::path::Path>,
    truth_every: Option<Duration>,
    time_zero: Option<Duration>,
    realtime: &RealTimeOptions,
) -> anyhow::Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let on_signal = Arc::clone(&stop);
    ctrlc::set_handler(move || on_signal.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    realtime.apply_to_this_thread();
    let mut socket = RawSocket::open(iface, Duration::from_millis(20))?;
    let mut capture = match capture {
        Some(path) => {
            let file = std::fs::File::create(path).with_context(|| path.display().to_string())?;
            Some(PcapngWriter::new(std::io::BufWriter::new(file)).with_context(|| path.display().to_string())?)
        }
        None => None,
    };
    // Instant is CLOCK_MONOTONIC here: time 0 that long before now.
    let since_zero = time_zero.map_or(Duration::ZERO, |zero| cmor_realtime::monotonic_now().saturating_sub(zero));
    let start = Instant::now().checked_sub(since_zero).unwrap_or_else(Instant::now);
    let until = realtime.until();
    let mut buffer = vec![0u8; 2048];
    let (mut frames, mut refused, mut lost) = (0u64, 0u64, 0u64);
    let mut processing = hdrhistogram::Histogram::<u64>::new(3).context("histogram")?;
    // What each frame would take on the robot's wire: 100 Mbit/s there and back and 1 µs
    // through each SubDevice each way (the timing model), beside what the emulator took.
    let mut on_the_wire = hdrhistogram::Histogram::<u64>::new(3).context("histogram")?;
    let mut largest_frame_bytes = 0;
    let mut next_truth = Duration::ZERO;
    let out = std::io::stdout();
    while !stop.load(Ordering::SeqCst) && until.is_none_or(|until| start.elapsed() < until) {
        if let Some(every) = truth_every
            && start.elapsed() >= next_truth
        {
            use std::io::Write as _;
            next_truth = (next_truth + every).max(start.elapsed());
            let frames: Vec<String> = hardware.truth_messages().iter().map(|m| m.encode().to_string()).collect();
            let at_ns = cmor_realtime::monotonic_now().as_nanos() as u64;
            writeln!(out.lock(), "{}", serde_json::json!({ "at_monotonic_ns": at_ns, "truth": frames }))?;
        }
        let Some(len) = socket.receive(&mut buffer)? else {
            // No frame for a while: the robot's time passes all the same (watchdogs, ramps).
            hardware.advance(Duration::from_micros(start.elapsed().as_micros() as u64));
            continue;
        };
        let arrived = Instant::now();
        // Whole microseconds, the capture's resolution: a replay of the capture then runs the
        // plant at exactly the times this run did.
        let now = Duration::from_micros((arrived - start).as_micros() as u64);
        if let Some(capture) = &mut capture {
            capture.frame(now.as_micros() as u64, &buffer[..len])?;
        }
        match hardware.process(&mut buffer[..len], now) {
            // A fault on the segment ate it: nothing goes back.
            Ok(Passage::Lost(_)) => lost += 1,
            Ok(Passage::Returned) => {
                socket.send(&buffer[..len])?;
                if let Some(capture) = &mut capture {
                    capture.frame((start.elapsed().as_micros() as u64).max(now.as_micros() as u64), &buffer[..len])?;
                }
                frames += 1;
                largest_frame_bytes = largest_frame_bytes.max(len);
                let _ = processing.record(arrived.elapsed().as_nanos() as u64);
                let _ = on_the_wire.record(hardware.segment().round_trip_ns(len));
            }
            Err(error) => {
                refused += 1;
                tracing::warn!(%error, "frame refused");
            }
        }
    }
    if let Some(capture) = capture {
        capture.finish()?;
    }
    let pose = hardware.plant().pose();
    let sync0 = hardware.segment().sync0_stats();
    let us = |q: f64| processing.value_at_quantile(q) as f64 / 1e3;
    let wire_us = |q: f64| on_the_wire.value_at_quantile(q) as f64 / 1e3;
    println!(
        "{}",
        serde_json::json!({
            "ethercat": { "frames": frames, "refused": refused, "lost": lost, "processing_us": { "p50": us(0.5), "p99": us(0.99), "max": processing.max() as f64 / 1e3 }, "frame_time_on_the_wire_us": { "p50": wire_us(0.5), "max": on_the_wire.max() as f64 / 1e3 }, "largest_frame_bytes": largest_frame_bytes },
            // How the drives' outputs met their SYNC0 events (margins to 10 µs).
            "sync0": sync0.margin_quantile_ns(0.5).map(|p50| serde_json::json!({
                "applied": sync0.applied, "without_new_outputs": sync0.without_new_outputs,
                "overwritten": sync0.overwritten, "margin_p50_us": p50 as f64 / 1e3,
                "margin_max_us": sync0.max_margin_ns as f64 / 1e3,
            })),
            // The plant's truth at the end: where the robot is and how fast it really moves.
            "truth": { "x_m": pose.x_m, "y_m": pose.y_m, "heading_rad": pose.heading_rad, "speed_m_s": hardware.plant().body_velocity().speed_m_s },
        })
    );
    Ok(())
}
