//! The vcan test set: SocketCAN on a real kernel CAN stack, checked with can-utils.
//!
//! The tests that need vcan0 are `#[ignore]`d on the host; `vcan_test_set_runs_on_real_vcan`
//! runs them all, in this same binary, through `vcan-setup/vcan-vm.sh`: directly where the
//! host has vcan, inside a User-mode Linux guest where its kernel has no CAN. So
//! `cargo test --workspace` covers them on any machine that can boot the guest.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use cmor_bus::{Received, SocketCanPort};
use cmor_protocol::robot::RobotMessage;
use cmor_protocol::{CanId, Frame};
use cmor_recorder::candump::parse_line;

const VCAN_TESTS: usize = 5;
const RECEIVE_TIMEOUT: Duration = Duration::from_secs(2);

fn frame(id: u16, data: &[u8]) -> Frame {
    Frame::new(CanId::standard(id).unwrap(), data).unwrap()
}

fn receive_data(port: &SocketCanPort) -> Frame {
    match port.receive(RECEIVE_TIMEOUT).unwrap() {
        Some(Received::Data(frame)) => frame,
        other => panic!("expected a data frame on {}, got {other:?}", port.interface()),
    }
}

#[test]
fn vcan_test_set_runs_on_real_vcan() {
    if std::env::var_os("CMOR_IN_VCAN_VM").is_some() {
        return; // inside the guest, the ignored tests are the ones run
    }
    let host_has_vcan = Path::new("/sys/module/vcan").exists();
    if !host_has_vcan && !Path::new("/usr/bin/linux.uml").exists() {
        assert!(
            std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(),
            "no vcan on this host and no user-mode-linux to boot a guest with it"
        );
        eprintln!("skipped: no vcan here and no user-mode-linux (apt install user-mode-linux; .ci/run does)");
        return;
    }
    let runner = Path::new(env!("CARGO_MANIFEST_DIR")).join("../vcan-setup/vcan-vm.sh");
    let this_binary = std::env::current_exe().unwrap();
    let output = Command::new(runner)
        .arg(this_binary)
        .args(["--ignored", "--test-threads=1"])
        .stdin(Stdio::null())
        .output()
        .expect("vcan-setup/vcan-vm.sh runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    println!("{stdout}");
    eprintln!("{stderr}");
    assert!(output.status.success(), "the vcan test set failed (exit {:?})", output.status.code());
    assert!(stdout.contains(&format!("test result: ok. {VCAN_TESTS} passed")), "not every vcan test ran: {stdout}");
}

#[test]
#[ignore = "needs vcan0"]
fn frames_cross_vcan_between_two_sockets() {
    let sender = SocketCanPort::open("vcan0").unwrap();
    let receiver = SocketCanPort::open("vcan0").unwrap();
    let frames = [
        frame(0x080, &[]),
        frame(0x181, &[0x37, 0x06, 0x10, 0x27, 0x00, 0x00]),
        Frame::new(CanId::extended(0x1ABC_DE01).unwrap(), &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
    ];
    for sent in &frames {
        sender.send(sent).unwrap();
        assert_eq!(&receive_data(&receiver), sent);
    }
    // The sender does not see its own frames unless asked to.
    assert_eq!(sender.receive(Duration::from_millis(50)).unwrap(), None);
}

#[test]
#[ignore = "needs vcan0"]
fn kernel_filters_pass_only_matching_ids() {
    let sender = SocketCanPort::open("vcan0").unwrap();
    let receiver = SocketCanPort::open("vcan0").unwrap();
    // TPDO1 of every node: 0x181–0x1FF.
    receiver.set_filters(&[(0x180, 0x780)]).unwrap();
    sender.send(&frame(0x201, &[0; 6])).unwrap();
    sender.send(&frame(0x182, &[1; 6])).unwrap();
    assert_eq!(receive_data(&receiver), frame(0x182, &[1; 6]));
    assert_eq!(receiver.receive(Duration::from_millis(50)).unwrap(), None);
}

/// Waits until `candump` has bound its socket (it shows in the kernel's receive list).
fn wait_for_listener(before: usize) {
    for _ in 0..200 {
        let lines = std::fs::read_to_string("/proc/net/can/rcvlist_all").map_or(0, |t| t.lines().count());
        if lines > before {
            return;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    panic!("candump did not bind to vcan0");
}

#[test]
#[ignore = "needs vcan0 and can-utils"]
fn candump_sees_our_frames_as_we_sent_them() {
    let before = std::fs::read_to_string("/proc/net/can/rcvlist_all").map_or(0, |t| t.lines().count());
    let candump = Command::new("candump").args(["-L", "-n", "3", "vcan0"]).stdout(Stdio::piped()).spawn().unwrap();
    wait_for_listener(before);
    let sender = SocketCanPort::open("vcan0").unwrap();
    let frames = [frame(0x701, &[0x05]), frame(0x201, &[0x0F, 0x00, 0x10, 0x27, 0, 0]), frame(0x080, &[])];
    for sent in &frames {
        sender.send(sent).unwrap();
    }
    let output = candump.wait_with_output().unwrap();
    let text = String::from_utf8(output.stdout).unwrap();
    let seen: Vec<Frame> = text.lines().map(|line| parse_line(line).unwrap().2).collect();
    assert_eq!(seen, frames, "{text}");
    assert!(text.lines().all(|line| line.contains(" vcan0 ")), "{text}");
}

#[test]
#[ignore = "needs vcan0 and can-utils"]
fn cansend_frames_are_decoded_or_rejected_with_the_reason() {
    let receiver = SocketCanPort::open("vcan0").unwrap();
    let cansend = |spec: &str| {
        let status = Command::new("cansend").args(["vcan0", spec]).status().unwrap();
        assert!(status.success(), "cansend vcan0 {spec}");
        receive_data(&receiver)
    };
    // Drive 1's TPDO1: statusword 0x0637 (operation enabled), velocity 10.000 rad/s.
    match RobotMessage::decode(&cansend("181#3706102700 00".replace(' ', "").as_str())) {
        Ok(RobotMessage::DriveStatus(status)) => assert!((status.velocity_actual_rad_s - 10.0).abs() < 1e-9),
        other => panic!("{other:?}"),
    }
    let too_short = RobotMessage::decode(&cansend("181#37")).unwrap_err().to_string();
    assert!(too_short.contains("expected 6 data bytes"), "{too_short}");
    let extended = RobotMessage::decode(&cansend("12345678#00")).unwrap_err().to_string();
    assert!(extended.contains("extended"), "{extended}");
}

#[test]
#[ignore = "needs vcan0"]
fn receive_gives_up_after_its_timeout() {
    let receiver = SocketCanPort::open("vcan0").unwrap();
    receiver.set_filters(&[(0x7FF, 0x7FF)]).unwrap();
    let start = std::time::Instant::now();
    assert_eq!(receiver.receive(Duration::from_millis(100)).unwrap(), None);
    assert!(start.elapsed() >= Duration::from_millis(90));
}
