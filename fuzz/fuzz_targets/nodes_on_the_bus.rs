//! A rogue node on the robot bus: the bytes are a sequence of frames (2 bytes of identifier, a
//! length, the data) with control cycles between them, fed to a tracking controller and to the
//! emulated nodes. Neither panics, and the controller's wheel set-points stay finite and
//! within its limits whatever it is sent.
#![no_main]

use std::time::Duration;

use cmor_bus::BusKind;
use cmor_controller::Controller;
use cmor_controller::ControllerFile;
use cmor_drive_emulator::{Emulator, EmulatorConfig};
use cmor_protocol::{CanId, Frame};

const CONFIG: &str = "control_period_s = 0.01\n[trajectory]\nkind = \"circle\"\nradius_m = 1.5\nspeed_m_s = 1.0\n";

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let config = ControllerFile::from_text(CONFIG, std::path::Path::new("fuzz.toml")).expect("the fuzz config loads");
    let limit = config.limits.max_wheel_speed_rad_s;
    let mut controller = Controller::new(config).expect("controller");
    let mut emulator = Emulator::new(EmulatorConfig::default()).expect("emulator");
    let mut now = Duration::ZERO;
    let mut rest = data;
    while let [high, low, len, tail @ ..] = rest {
        let len = usize::from(*len % 9).min(tail.len());
        let (payload, next) = tail.split_at(len);
        rest = next;
        let id = u16::from_le_bytes([*high, *low]);
        if id & 0x8000 != 0 {
            // A control cycle, with the frames the two cores exchange.
            now += Duration::from_millis(10);
            controller.tick(now);
            emulator.tick(now);
            for _ in 0..4 {
                while let Some(frame) = controller.poll_transmit() {
                    let _ = emulator.handle(BusKind::Robot, &frame, now);
                }
                while let Some(out) = emulator.poll_transmit() {
                    if out.bus == BusKind::Robot {
                        let _ = controller.handle(&out.frame, now);
                    }
                }
            }
            let s = controller.telemetry().setpoints;
            for wheel_rad_s in [s.right_rad_s, s.left_rad_s] {
                assert!(wheel_rad_s.is_finite() && wheel_rad_s.abs() <= limit * (1.0 + 1e-9), "{s:?}");
            }
            continue;
        }
        let Ok(frame) = Frame::new(CanId::Standard(id & 0x7FF), payload) else { continue };
        let _ = controller.handle(&frame, now);
        let _ = emulator.handle(BusKind::Robot, &frame, now);
    }
});
