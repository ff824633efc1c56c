//! Lockstep speed: simulated seconds per wall-clock second at a 1 ms control period on the
//! kinematic plant (ideal and lagged) and the physical plant on the vertical plane, no samples
//! kept; then the lagged plant with full
//! recording (MCAP; the report is not part of the run) against the same without,
//! and the recording's bytes per simulated second; then the lagged plant over EtherCAT (the
//! controller as ethercrab's MainDevice, the in-process segment) against the same on CAN's
//! instant bus. Prints medians of several runs and the ratios. Run with `cargo bench -p cmor-harness --bench lockstep_speed` (`-- recording` for the recording comparison alone).

use std::path::Path;
use std::time::Instant;

use cmor_harness::lockstep;
use cmor_harness::recording::{self, RecordingOptions, RunRecorder};
use cmor_harness::run::RunOptions;
use cmor_scenario::{self as scenario, ScenarioVariant};

const RUNS: usize = 7;
const SIMULATED_S: f64 = 60.0;
const CONTROL_PERIOD_S: f64 = 0.001;

fn scenario_text(plant: &str) -> String {
    scenario_on(plant, "bitrate_bps = 1000000\nmodel = \"instant\"")
}

fn scenario_on(plant: &str, bus: &str) -> String {
    format!(
        r#"
name = "bench"
duration_s = {SIMULATED_S}
control_period_s = {CONTROL_PERIOD_S}
seed = 1
{plant}
# The lockstep core's speed at the paper's 1 ms, which a CAN bus cannot carry: on the
# arbitrated default the loop would stop on starved frames and the figures measure a stopped
# robot.
[bus]
{bus}
[trajectory]
kind = "circle"
radius_m = 1.5
speed_m_s = 1.0
"#
    )
}

/// CPU seconds this process has used, all threads (Linux `/proc/self/stat`, in clock ticks of
/// 10 ms: a run of a second is measured to about 1 %).
fn process_cpu_s() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    // Fields after the command name, which is in parentheses and may hold spaces.
    let after_name = stat.rsplit_once(')').map_or("", |(_, rest)| rest);
    let fields: Vec<&str> = after_name.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are fields 14 and 15 of the whole line: 12 and 13 after the name.
    (ticks(11) + ticks(12)) / 100.0
}

/// Wall seconds of one run, its CPU seconds (all threads), and the recording's size in bytes
/// when recording.
fn run_once(variant: &ScenarioVariant, record_into: Option<&Path>) -> (f64, f64, u64) {
    let cpu_start = process_cpu_s();
    let start = Instant::now();
    let mut recorder = record_into.map(|dir| {
        RunRecorder::start(dir, recording::run_metadata(variant, "lockstep"), &RecordingOptions::default())
            .expect("recorder starts")
    });
    let outcome = lockstep::run_recorded(variant, RunOptions::default(), recorder.as_mut()).expect("bench run");
    let bytes = recorder.map_or(0, |r| r.finish().expect("recording finishes").bytes);
    assert!(outcome.passed, "the bench scenario must track");
    (start.elapsed().as_secs_f64(), process_cpu_s() - cpu_start, bytes)
}

struct Figures {
    median_s: f64,
    /// CPU seconds of the median run, every thread.
    cpu_s: f64,
    min_s: f64,
    max_s: f64,
    bytes: u64,
}

fn measure(variant: &ScenarioVariant, record_into: Option<&Path>) -> Figures {
    figures((0..RUNS).map(|_| run_once(variant, record_into)).collect())
}

fn figures(mut runs: Vec<(f64, f64, u64)>) -> Figures {
    runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let median = runs[runs.len() / 2];
    Figures { median_s: median.0, cpu_s: median.1, min_s: runs[0].0, max_s: runs[runs.len() - 1].0, bytes: median.2 }
}

/// Runs without and with recording, alternated so that both see the same machine (a shared
/// 2-core host drifts by tens of percent over a minute): both sets of figures, and the median
/// of the pairs' speed ratios.
fn measure_recording(variant: &ScenarioVariant, dir: &Path) -> (Figures, Figures, f64) {
    let (mut plain, mut recorded, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..RUNS {
        let without = run_once(variant, None);
        let with = run_once(variant, Some(dir));
        ratios.push(without.0 / with.0);
        plain.push(without);
        recorded.push(with);
    }
    ratios.sort_by(f64::total_cmp);
    (figures(plain), figures(recorded), ratios[RUNS / 2])
}

fn print(label: &str, figures: &Figures) {
    let cycles = SIMULATED_S / CONTROL_PERIOD_S;
    println!(
        "  {label:<28} median {:.3} s wall → {:.0}× real time ({:.2} µs per cycle, {:.2} µs of CPU on all \
         threads; min {:.3} s, max {:.3} s)",
        figures.median_s,
        SIMULATED_S / figures.median_s,
        figures.median_s / cycles * 1e6,
        figures.cpu_s / cycles * 1e6,
        figures.min_s,
        figures.max_s
    );
}

fn main() {
    let slip = "[slip]\nright_ratio = 0.1\nleft_ratio = 0.1\n";
    let lagged = format!("[plant]\nmodel = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n{slip}");
    let physical = "[plant]\nmodel = \"physical\"\ntilt_deg = 90.0\n";
    println!("lockstep speed, 1 ms control period, {SIMULATED_S} s simulated per run, median of {RUNS} runs");
    let parse = |plant: &str| {
        scenario::parse(&scenario_text(plant), Path::new("bench.toml")).expect("bench scenario parses").remove(0)
    };
    // `cargo bench … -- recording`: the recording comparison alone (cargo adds `--bench`).
    let recording_only = std::env::args().skip(1).any(|arg| arg == "recording");
    if !recording_only {
        print("ideal kinematic plant", &measure(&parse(slip), None));
        print("physical plant, vertical", &measure(&parse(physical), None));
    }
    let lagged = parse(&lagged);
    let dir = std::env::temp_dir().join("cmor-bench-recording");
    let (plain, recorded, ratio) = measure_recording(&lagged, &dir);
    print("lagged kinematic plant", &plain);
    print("lagged, full recording", &recorded);
    println!(
        "  recording on / off speed ratio {ratio:.2}, median of {RUNS} alternated pairs (target ≥ 0.5); {:.0} kB \
         of MCAP per simulated second",
        recorded.bytes as f64 / SIMULATED_S / 1e3
    );
    let _ = std::fs::remove_dir_all(&dir);
    if recording_only {
        return;
    }
    let lagged_text = format!("[plant]\nmodel = \"lagged\"\ntime_constant_s = 0.02\naccel_limit_rad_s2 = 50.0\n{slip}");
    let ethercat = scenario::parse(&scenario_on(&lagged_text, "kind = \"ethercat\""), Path::new("bench.toml"))
        .expect("bench scenario parses")
        .remove(0);
    let over_ethercat = measure(&ethercat, None);
    print("lagged, over EtherCAT", &over_ethercat);
    println!("  EtherCAT / CAN (instant bus) lockstep speed ratio {:.2}", plain.median_s / over_ethercat.median_s);
}
