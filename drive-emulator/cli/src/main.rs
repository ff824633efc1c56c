//! `drive-emulator`: the robot's hardware on SocketCAN — four CiA 402 drives, the force
//! sensors and the pose source on the robot bus, the ground truth on the test bus — with the
//! plant, sensors, slip schedule and faults of an `emulator.toml` (see
//! `cmor_drive_emulator::EmulatorFile`; `harness run --bus` writes one per run), in real time.
//!
//! ```sh
//! drive-emulator --bus vcan0 --test-bus vcan1 --config emulator.toml
//! ```
//!
//! SIGINT/SIGTERM ends it cleanly and prints its timing figures on stdout as one JSON line
//! `{"timing": …}`. Killed
//! outright, it simply falls silent, as powered-off hardware does.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::Parser;
use cmor_bus::SocketCanPort;
use cmor_drive_emulator::{Emulator, EmulatorCore, EmulatorFile};
use cmor_realtime::{BusPort, RealTimeOptions};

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
    #[command(flatten)]
    realtime: RealTimeOptions,
}

fn main() -> anyhow::Result<()> {
    cmor_realtime::init_logging();
    let cli = Cli::parse();
    let config = EmulatorFile::load(&cli.config)?;
    let period = config.sync_period;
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
