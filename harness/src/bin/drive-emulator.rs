//! `drive-emulator`: the robot's hardware on SocketCAN — four CiA 402 drives, the force
//! sensors and the pose source on the robot bus, the ground truth on the test bus — with the
//! plant, sensors and slip schedule of a scenario file, in real time.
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
use cmor_drive_emulator::Emulator;
use cmor_harness::realtime_run::EmulatorCore;
use cmor_realtime::{BusPort, RealTimeOptions};
use cmor_scenario as scenario;

#[derive(Debug, Parser)]
#[command(name = "drive-emulator", version, about = "CMo-R hardware emulated on SocketCAN: drives, sensors, plant")]
struct Cli {
    /// The robot bus (SocketCAN interface).
    #[arg(long, default_value = "vcan0")]
    bus: String,
    /// The test bus, for ground truth and plant commands.
    #[arg(long, default_value = "vcan1")]
    test_bus: String,
    /// Scenario file (TOML): its plant, sensors, slip schedule, start pose and period are used.
    #[arg(long)]
    scenario: PathBuf,
    /// Which sweep variant, by index, when the file has a sweep.
    #[arg(long, default_value_t = 0)]
    variant: usize,
    #[command(flatten)]
    realtime: RealTimeOptions,
}

fn main() -> anyhow::Result<()> {
    cmor_realtime::init_logging();
    let cli = Cli::parse();
    let variant = scenario::load_variant(&cli.scenario, cli.variant)?;
    let scenario = &variant.scenario;
    let emulator = Emulator::new(scenario.emulator_config()?).with_context(|| variant.name.clone())?;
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
    let mut node = EmulatorCore(emulator, Default::default());
    let figures = cmor_realtime::run(&mut node, &ports, scenario.control_period(), &stop, until)?;
    let rpdo_to_applied = cmor_harness::lockstep::latency_percentiles(&node.0.stats().rpdo_to_applied);
    println!("{}", serde_json::json!({ "timing": figures, "rpdo_to_applied": rpdo_to_applied }));
    Ok(())
}
