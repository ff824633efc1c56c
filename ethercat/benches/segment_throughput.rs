//! Frames per second through the in-process segment of the robot (nine SubDevices in OP): the
//! cyclic frame a MainDevice sends each period (one LRW of the 112-byte process image and a BRD
//! of AL status), processed in place. Prints the median of several runs and the time per frame.
//! Run with `cargo bench -p cmor-ethercat --bench segment_throughput`.

use std::time::Instant;

use cmor_ethercat::frame::{build, datagrams, working_counter};
use cmor_ethercat::robot::robot_sub_devices;
use cmor_ethercat::{Segment, registers as reg};

const FRAMES: u64 = 200_000;
const RUNS: usize = 7;

fn send(segment: &mut Segment, datagrams_: &[(u8, u8, u32, &[u8])]) -> Vec<u16> {
    let mut frame = build([0x10; 6], datagrams_);
    assert_eq!(segment.process(&mut frame, 0).expect("well-formed"), cmor_ethercat::Passage::Returned);
    datagrams(&frame).unwrap().iter().map(|span| working_counter(&frame, span)).collect()
}

fn sm(start: u16, len: u16, control: u8) -> [u8; 8] {
    let [s0, s1] = start.to_le_bytes();
    let [l0, l1] = len.to_le_bytes();
    [s0, s1, l0, l1, control, 0, 1, 0]
}

fn fmmu(logical: u32, len: u16, physical: u16, write: bool) -> [u8; 16] {
    let mut bytes = [0u8; 16];
    bytes[0..4].copy_from_slice(&logical.to_le_bytes());
    bytes[4..6].copy_from_slice(&len.to_le_bytes());
    bytes[7] = 7;
    bytes[8..10].copy_from_slice(&physical.to_le_bytes());
    bytes[11] = if write { 2 } else { 1 };
    bytes[12] = 1;
    bytes
}

/// The segment brought to OP as SOEM does it: station addresses, mailbox and process-data
/// SyncManagers, FMMUs onto one logical image (outputs first), INIT → PREOP → SAFEOP → OP.
fn segment_in_op() -> (Segment, u32) {
    let mut segment = Segment::new(robot_sub_devices());
    let mut logical = 0u32;
    let mut outputs = Vec::new();
    for position in 0..9u16 {
        let station = 0x1001 + position;
        let adp = 0u16.wrapping_sub(position);
        send(
            &mut segment,
            &[(0x02, 0, u32::from(adp) | u32::from(reg::STATION_ADDRESS) << 16, &station.to_le_bytes())],
        );
        let fp = |register: u16| u32::from(station) | u32::from(register) << 16;
        if position < 4 {
            send(
                &mut segment,
                &[
                    (0x05, 0, fp(reg::SM_BASE), &sm(0x1000, 128, 0x26)),
                    (0x05, 0, fp(reg::SM_BASE + 8), &sm(0x1080, 128, 0x22)),
                ],
            );
            send(
                &mut segment,
                &[
                    (0x05, 0, fp(reg::SM_BASE + 16), &sm(0x1100, 6, 0x64)),
                    (0x05, 0, fp(reg::SM_BASE + 24), &sm(0x1180, 12, 0x20)),
                ],
            );
            outputs.push((fp(reg::FMMU_BASE), logical));
            logical += 6;
        } else {
            let len = if position == 8 { 16 } else { 6 };
            send(&mut segment, &[(0x05, 0, fp(reg::SM_BASE), &sm(0x1000, len, 0x00))]);
        }
    }
    for (address, start) in outputs {
        send(&mut segment, &[(0x05, 0, address, &fmmu(start, 6, 0x1100, true))]);
    }
    for position in 0..9u16 {
        let station = 0x1001 + position;
        let (len, physical, register) = match position {
            0..4 => (12, 0x1180, reg::FMMU_BASE + 16),
            8 => (16, 0x1000, reg::FMMU_BASE),
            _ => (6, 0x1000, reg::FMMU_BASE),
        };
        send(
            &mut segment,
            &[(0x05, 0, u32::from(station) | u32::from(register) << 16, &fmmu(logical, len, physical, false))],
        );
        logical += u32::from(len);
    }
    for state in [0x02u16, 0x04, 0x08] {
        send(&mut segment, &[(0x08, 0, u32::from(reg::AL_CONTROL) << 16, &state.to_le_bytes())]);
    }
    assert!(segment.sub_devices().iter().all(|s| s.state() == cmor_ethercat::al::AlState::Op), "{segment:?}");
    (segment, logical)
}

fn main() {
    let (mut segment, image_len) = segment_in_op();
    let image = vec![0u8; image_len as usize];
    let template = build([0x10; 6], &[(0x0C, 1, 0, &image), (0x07, 2, u32::from(reg::AL_STATUS) << 16, &[0, 0])]);
    let wkc = {
        let mut frame = template.clone();
        assert_eq!(segment.process(&mut frame, 0).unwrap(), cmor_ethercat::Passage::Returned);
        datagrams(&frame).unwrap().iter().map(|s| working_counter(&frame, s)).collect::<Vec<_>>()
    };
    assert_eq!(wkc, [17, 9], "the cyclic frame's working counters");
    let mut rates = Vec::new();
    for _ in 0..RUNS {
        let start = Instant::now();
        let mut frame = template.clone();
        for k in 0..FRAMES {
            frame.copy_from_slice(&template);
            assert_eq!(segment.process(&mut frame, k * 1_000_000).unwrap(), cmor_ethercat::Passage::Returned);
        }
        rates.push(FRAMES as f64 / start.elapsed().as_secs_f64());
    }
    rates.sort_by(f64::total_cmp);
    let median = rates[RUNS / 2];
    println!(
        "in-process segment, 9 SubDevices in OP, {} B frame (LRW {image_len} B + BRD): median {:.0} frames/s ({:.2} µs per frame), runs {:.0}–{:.0}",
        template.len(),
        median,
        1e6 / median,
        rates[0],
        rates[RUNS - 1]
    );
}
