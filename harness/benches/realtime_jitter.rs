//! Real-time figures: the controller and emulator cores on threads of their own, at 1 kHz and
//! 200 Hz, over an in-process bus (the host has no CAN) or, with `--vcan`, over vcan0/vcan1
//! (run it in the guest: `vcan-setup/bench-vcan.sh`). Prints each core's cycle start jitter
//! (p50, p99, max), compute time and deadline misses, and — with `--vcan` — the round trip of
//! one frame between two sockets. Run with `cargo bench -p cmor-harness --bench realtime_jitter`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use cmor_bus::{FrameTransport, ThreadBus};
use cmor_bus::{Received, SocketCanPort};
use cmor_controller::ControllerFile;
use cmor_controller::{Controller, Phase};
use cmor_drive_emulator::EmulatorCore;
use cmor_drive_emulator::PlanePose;
use cmor_drive_emulator::{Emulator, EmulatorConfig};
use cmor_protocol::{CanId, Frame};
use cmor_realtime::{BusPort, PeriodicCore, TimingFigures};

const RUN: Duration = Duration::from_secs(5);
const ROUND_TRIPS: usize = 5000;

struct ControllerCore(Controller);

impl PeriodicCore for ControllerCore {
    fn tick(&mut self, now: Duration) {
        self.0.tick(now);
    }
    fn handle(&mut self, _bus: usize, frame: &Frame, now: Duration) {
        let _ = self.0.handle(frame, now);
    }
    fn poll_transmit(&mut self) -> Option<(usize, Frame)> {
        self.0.poll_transmit().map(|frame| (0, frame))
    }
}

fn cores(period: Duration) -> (ControllerCore, EmulatorCore) {
    let file: ControllerFile = toml::from_str(&format!(
        "control_period_s = {}\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n",
        period.as_secs_f64()
    ))
    .expect("bench controller config");
    let config = file.config().expect("valid");
    let start = config.trajectory.start_pose();
    let emulator = Emulator::new(EmulatorConfig {
        sync_period: period,
        initial_pose: PlanePose { x_m: start.x_m, y_m: start.y_m, heading_rad: start.heading_rad },
        ..EmulatorConfig::default()
    })
    .expect("bench emulator");
    (ControllerCore(Controller::new(config).expect("controller")), EmulatorCore::new(emulator))
}

/// Both cores for `RUN`, on the given buses: (controller, emulator, controller tracking?).
fn run_pair(
    period: Duration,
    robot: [Arc<dyn FrameTransport>; 2],
    test: Arc<dyn FrameTransport>,
) -> (TimingFigures, TimingFigures, bool) {
    let (mut controller, mut emulator) = cores(period);
    let stop = Arc::new(AtomicBool::new(false));
    let [robot_controller, robot_emulator] = robot;
    let emulator_stop = Arc::clone(&stop);
    let emulator_thread = std::thread::spawn(move || {
        let ports = [BusPort { port: robot_emulator }, BusPort { port: test }];
        cmor_realtime::run(&mut emulator, &ports, period, &emulator_stop, Some(RUN + Duration::from_millis(200)))
    });
    std::thread::sleep(Duration::from_millis(50));
    let controller_stop = Arc::new(AtomicBool::new(false));
    let figures =
        cmor_realtime::run(&mut controller, &[BusPort { port: robot_controller }], period, &controller_stop, Some(RUN))
            .expect("controller runs");
    stop.store(true, Ordering::Relaxed);
    let emulator_figures = emulator_thread.join().expect("emulator thread").expect("emulator runs");
    (figures, emulator_figures, controller.0.phase() == Phase::Tracking)
}

fn print(label: &str, figures: &TimingFigures) {
    println!(
        "    {label:<10} start jitter p50 {:>6.0} µs  p99 {:>6.0} µs  max {:>7.0} µs | compute p50 {:>5.0} µs  p99 {:>6.0} µs | deadline misses {} of {} cycles",
        figures.start_jitter.p50_us,
        figures.start_jitter.p99_us,
        figures.start_jitter.max_us,
        figures.compute.p50_us,
        figures.compute.p99_us,
        figures.deadline_misses,
        figures.cycles
    );
}

/// One frame out through one socket and back through another, `ROUND_TRIPS` times.
fn round_trip() -> (f64, f64, f64) {
    let a = SocketCanPort::open("vcan0").expect("vcan0");
    let b = Arc::new(SocketCanPort::open("vcan0").expect("vcan0"));
    let echo = Arc::clone(&b);
    let echoer = std::thread::spawn(move || {
        for _ in 0..ROUND_TRIPS {
            match echo.receive(Duration::from_secs(1)).expect("echo receives") {
                Some(Received::Data(frame)) => {
                    let reply = Frame::new(CanId::standard(0x581).unwrap(), frame.data()).unwrap();
                    echo.send(&reply).expect("echo sends");
                }
                other => panic!("echo got {other:?}"),
            }
        }
    });
    let request = Frame::new(CanId::standard(0x601).unwrap(), &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0]).unwrap();
    let mut times_us: Vec<f64> = Vec::with_capacity(ROUND_TRIPS);
    for _ in 0..ROUND_TRIPS {
        let sent = Instant::now();
        a.send(&request).expect("send");
        loop {
            if let Some(Received::Data(frame)) = a.receive(Duration::from_secs(1)).expect("receive")
                && frame.id().raw() == 0x581
            {
                break;
            }
        }
        times_us.push(sent.elapsed().as_secs_f64() * 1e6);
    }
    echoer.join().expect("echo thread");
    times_us.sort_by(f64::total_cmp);
    let at = |q: f64| times_us[((times_us.len() - 1) as f64 * q) as usize];
    (at(0.5), at(0.99), times_us[times_us.len() - 1])
}

fn main() {
    let vcan = std::env::args().any(|a| a == "--vcan");
    println!(
        "real-time cores, {} s per rate, over {}",
        RUN.as_secs(),
        if vcan { "vcan0/vcan1 (SocketCAN)" } else { "an in-process bus (threads)" }
    );
    for hz in [1000u64, 200] {
        let period = Duration::from_micros(1_000_000 / hz);
        let (robot, test): ([Arc<dyn FrameTransport>; 2], Arc<dyn FrameTransport>) = if vcan {
            (
                [
                    Arc::new(SocketCanPort::open("vcan0").expect("vcan0")),
                    Arc::new(SocketCanPort::open("vcan0").expect("vcan0")),
                ],
                Arc::new(SocketCanPort::open("vcan1").expect("vcan1")),
            )
        } else {
            let robot = ThreadBus::new("robot");
            let test = ThreadBus::new("test");
            let _harness_side = test.attach();
            ([Arc::new(robot.attach()), Arc::new(robot.attach())], Arc::new(test.attach()))
        };
        let (controller, emulator, tracking) = run_pair(period, robot, test);
        println!("  {hz} Hz (controller {})", if tracking { "tracking" } else { "NOT tracking" });
        print("controller", &controller);
        print("emulator", &emulator);
    }
    if vcan {
        let (p50, p99, max) = round_trip();
        println!(
            "  round trip, Rust SocketCanPort, {ROUND_TRIPS} frames: p50 {p50:.1} µs  p99 {p99:.1} µs  max {max:.1} µs"
        );
    }
}
