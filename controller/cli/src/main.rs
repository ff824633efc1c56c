//! `controller`: the program that would run on the robot. CANopen master for the four drives,
//! the force sensors and the pose source on a SocketCAN bus, or (`--ethercat IFACE`) their
//! EtherCAT MainDevice on a raw Ethernet interface, tracking its mission in real time.
//!
//! SIGINT/SIGTERM, or the end of `--duration-s`: every drive is commanded to quick stop for a
//! few cycles, then the program exits 0 and prints its timing figures on stdout as one JSON line `{"timing": …}`. With
//! `--telemetry` it also prints, after every cycle, `{"at_monotonic_ns": …, "telemetry": …}`:
//! its reference, estimate, slip estimate and command, stamped on the machine's monotonic clock
//! so that a bench can line them up with what it sees on the bus.

use std::io::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use cmor_bus::SocketCanPort;
use cmor_controller::ControllerFile;
use cmor_controller::{Controller, Phase};
use cmor_protocol::Frame;
use cmor_realtime::{BusPort, PeriodicCore, RealTimeOptions};

mod ethercat_link;

/// Cycles of quick stop sent after a stop is requested, before the program exits.
const STOPPING_CYCLES: u32 = 10;

#[derive(Debug, Parser)]
#[command(name = "controller", version, about = "CMo-R controller: CANopen master and tracking control over SocketCAN")]
struct Cli {
    /// The robot bus (SocketCAN interface).
    #[arg(long, default_value = "vcan0")]
    bus: String,
    /// Run as the EtherCAT MainDevice of the robot's segment on this raw Ethernet interface
    /// instead of CANopen on `--bus` (needs CAP_NET_RAW, as any EtherCAT master).
    #[arg(long, conflicts_with_all = ["bus", "dcf_dir"])]
    ethercat: Option<String>,
    /// Configuration file (TOML): `control_period_s`, `[robot]`, `[limits]`, `[controller]`, `[network]`, `[trajectory]`.
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    realtime: RealTimeOptions,
    /// Print each cycle's telemetry as a JSON line on stdout.
    #[arg(long)]
    telemetry: bool,
    /// After start-up, write each node's DCF (its EDS from the file's `[eds]`, with the values
    /// start-up wrote) into this folder as `node-0xNN.dcf`.
    #[arg(long)]
    dcf_dir: Option<PathBuf>,
    /// The bus bitrate the DCFs state (kbit/s).
    #[arg(long, default_value_t = 1000)]
    dcf_bitrate_kbps: u32,
}

/// Where the DCFs go, and what they are made from.
struct DcfOutput {
    dir: PathBuf,
    eds: cmor_controller::EdsFiles,
    config_file: PathBuf,
    bitrate_kbps: u32,
}

impl DcfOutput {
    /// Each node's DCF, on a thread of its own (file I/O stays out of the control loop). A
    /// node without an EDS, or one the EDS does not fit, is warned about; the robot runs on.
    fn write(&self, controller: &Controller) {
        let mut per_node: std::collections::BTreeMap<u8, Vec<_>> = Default::default();
        for (node, address, value) in controller.configuration_written() {
            per_node.entry(node.get()).or_default().push((*address, value.clone()));
        }
        let network = controller.network().clone();
        let (dir, eds, config_file, bitrate_kbps) =
            (self.dir.clone(), self.eds.clone(), self.config_file.clone(), self.bitrate_kbps);
        std::thread::spawn(move || {
            // Behind the control loop, whatever its scheduling (a SCHED_FIFO loop's threads
            // would inherit it).
            if let Err(error) = cmor_realtime::run_in_background() {
                tracing::warn!(%error, "the DCF writer runs at normal priority");
            }
            if let Err(error) = std::fs::create_dir_all(&dir) {
                tracing::warn!(dir = %dir.display(), %error, "DCF folder not created");
                return;
            }
            for (node, values) in per_node {
                let Some(node) = cmor_protocol::cia301::NodeId::new(node) else { continue };
                let Some(role) = network.role(node) else { continue };
                let name = match role {
                    cmor_protocol::network::Role::Drive(wheel) => format!("drive_{}", wheel.name()),
                    cmor_protocol::network::Role::ForceSensor(wheel) => format!("force_sensor_{}", wheel.name()),
                    cmor_protocol::network::Role::PoseSource => "pose_source".into(),
                    cmor_protocol::network::Role::Gyro => "gyro".into(),
                    cmor_protocol::network::Role::Controller => continue,
                };
                let Some(eds_path) = eds.of(role, &config_file) else {
                    tracing::warn!(node = node.get(), "no [eds] file for this node: no DCF written");
                    continue;
                };
                let written = std::fs::read_to_string(&eds_path)
                    .map_err(|e| format!("{}: {e}", eds_path.display()))
                    .and_then(|text| {
                        cmor_protocol::dcf::dcf(&text, node, &name, bitrate_kbps, &values)
                            .map_err(|e| format!("{}: {e}", eds_path.display()))
                    })
                    .and_then(|text| {
                        let path = dir.join(format!("node-0x{:02X}.dcf", node.get()));
                        std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))
                    });
                if let Err(error) = written {
                    tracing::warn!(node = node.get(), %error, "DCF not written");
                }
            }
        });
    }
}

static SIGNALLED: AtomicBool = AtomicBool::new(false);

struct ControllerNode {
    controller: Controller,
    stop: Arc<AtomicBool>,
    stopping_for: Option<u32>,
    telemetry: Option<std::io::Stdout>,
    rejections: cmor_realtime::RejectionLog,
    /// When `--duration-s` ends the run.
    until: Option<Duration>,
    /// `--dcf-dir`, until the DCFs are written.
    dcf: Option<DcfOutput>,
}

impl PeriodicCore for ControllerNode {
    fn tick(&mut self, now: Duration) {
        // A signal or the end of `--duration-s`: the drives are quick-stopped before the exit.
        let over = self.until.is_some_and(|until| now >= until);
        if (SIGNALLED.load(Ordering::Relaxed) || over) && self.stopping_for.is_none() {
            self.controller.request_stop();
            self.stopping_for = Some(0);
        }
        self.controller.tick(now);
        if self.controller.phase() != Phase::Configuring
            && !matches!(
                self.controller.phase(),
                Phase::SafeStop { reason: cmor_controller::StopReason::ConfigurationFailed(_) }
            )
            && let Some(dcf) = self.dcf.take()
        {
            dcf.write(&self.controller);
        }
        if let Some(out) = &self.telemetry {
            let line = serde_json::json!({
                "at_monotonic_ns": cmor_realtime::monotonic_now().as_nanos() as u64,
                "telemetry": self.controller.telemetry(),
            });
            // A reader that went away does not stop the robot.
            let _ = writeln!(out.lock(), "{line}");
        }
        if let Some(cycles) = &mut self.stopping_for {
            *cycles += 1;
            if *cycles > STOPPING_CYCLES {
                self.stop.store(true, Ordering::Relaxed);
            }
        }
    }

    fn handle(&mut self, _bus: usize, frame: &Frame, now: Duration) {
        if let Err(error) = self.controller.handle(frame, now) {
            self.rejections.reject(now, &error);
        }
    }

    fn poll_transmit(&mut self) -> Option<(usize, Frame)> {
        self.controller.poll_transmit().map(|frame| (0, frame))
    }
}

fn main() -> anyhow::Result<()> {
    cmor_realtime::init_logging();
    let cli = Cli::parse();
    let config = ControllerFile::load(&cli.config)?;
    if let Some(interface) = &cli.ethercat {
        ctrlc::set_handler(|| SIGNALLED.store(true, Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM handler")?;
        let summary = ethercat_link::run(config, interface, &cli.realtime, cli.telemetry)
            .with_context(|| format!("{}", cli.config.display()))?;
        println!("{summary}");
        return Ok(());
    }
    let mut controller = Controller::new(config.clone()).with_context(|| format!("{}", cli.config.display()))?;
    // The objects named as the nodes' EDS files name them, in messages.
    let eds = ControllerFile::load_eds_files(&cli.config)?;
    controller.set_object_names(eds.object_names(&cli.config, controller.network())?);
    let port = SocketCanPort::open(&cli.bus)?;
    ctrlc::set_handler(|| SIGNALLED.store(true, Ordering::SeqCst)).context("installing the SIGINT/SIGTERM handler")?;
    cli.realtime.apply_to_this_thread();
    let stop = Arc::new(AtomicBool::new(false));
    let telemetry = cli.telemetry.then(std::io::stdout);
    let mut node = ControllerNode {
        controller,
        stop: Arc::clone(&stop),
        stopping_for: None,
        telemetry,
        rejections: cmor_realtime::RejectionLog::default(),
        until: cli.realtime.until(),
        dcf: match cli.dcf_dir {
            Some(dir) => {
                Some(DcfOutput { dir, eds, config_file: cli.config.clone(), bitrate_kbps: cli.dcf_bitrate_kbps })
            }
            None => None,
        },
    };
    // The loop itself runs until the stop cycles are sent (`stop`), however the stop came.
    let figures = cmor_realtime::run(&mut node, &[BusPort { port: Arc::new(port) }], config.period, &stop, None)?;
    let phase = match node.controller.phase() {
        Phase::SafeStop { reason } => format!("safe stop: {}", node.controller.describe_stop(reason)),
        other => format!("{other:?}"),
    };
    eprintln!("controller: ended in {phase}");
    println!("{}", serde_json::json!({ "timing": figures }));
    Ok(())
}
