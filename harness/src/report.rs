//! Tables of results for a terminal and for Markdown (the README's comparison tables are this
//! output, pasted).

use std::fmt::Write as _;

use crate::metrics::EthercatMetrics;
use crate::run::RunOutcome;
use cmor_bus::{BusLoadMetrics, BusModel};

type Row = (&'static str, fn(&RunOutcome) -> String);

fn mm(value_m: f64) -> String {
    format!("{:.2}", value_m * 1e3)
}

const ROWS: &[Row] = &[
    ("tracking from (s)", |o| o.metrics.tracking_started_s.map_or("never".into(), |t| format!("{t:.3}"))),
    ("simulated (s)", |o| format!("{:.2}", o.simulated_s)),
    ("RMSE Xe (mm)", |o| mm(o.metrics.rmse_xe_m)),
    ("RMSE Ye (mm)", |o| mm(o.metrics.rmse_ye_m)),
    ("RMSE θe (rad)", |o| format!("{:.4}", o.metrics.rmse_heading_rad)),
    ("RMSE x (mm)", |o| mm(o.metrics.rmse_x_m)),
    ("RMSE y (mm)", |o| mm(o.metrics.rmse_y_m)),
    ("max position error (mm)", |o| mm(o.metrics.max_position_error_m)),
    ("final position error (mm)", |o| mm(o.metrics.final_position_error_m)),
    ("final θe (rad)", |o| format!("{:.4}", o.metrics.final_heading_error_rad)),
    ("final p̂ / true p", |o| format!("{:.4} / {:.4}", o.metrics.final_p_hat, o.metrics.final_true_p)),
    ("\u{2223}p̂ − p\u{2223} / p (%)", |o| format!("{:.2}", o.metrics.final_slip_error * 100.0)),
    ("guarded cycles", |o| format!("{} ({:.1} %)", o.metrics.guard_cycles, o.metrics.guard_fraction * 100.0)),
    ("saturated cycles", |o| o.metrics.saturated_cycles.to_string()),
    ("peak wheel command (rad/s)", |o| format!("{:.2}", o.metrics.peak_wheel_command_rad_s)),
    ("peak \u{2223}ω\u{2223} asked (rad/s)", |o| format!("{:.3e}", o.metrics.peak_yaw_rate_command_rad_s)),
    ("diverged", |o| if o.metrics.diverged { "YES".into() } else { "no".into() }),
    ("supervisor reaction", |o| match (&o.metrics.reaction, o.metrics.detection_s) {
        (Some(reaction), Some(detection)) => format!("{} after {:.0} ms", reaction.name(), detection * 1e3),
        _ if o.metrics.fault_start_s.is_some() => "none".into(),
        _ => "-".into(),
    }),
    ("stop distance / slide (mm)", |o| match (o.metrics.stop_distance_m, o.metrics.slide_after_stop_m) {
        (Some(distance), Some(slide)) => format!("{:.1} / {:.1}", distance * 1e3, slide * 1e3),
        _ => "-".into(),
    }),
    ("bus faults", |o| match o.metrics.bus_faults {
        Some(c) => format!(
            "lost {}, corrupted {}, delayed {}, duplicated {}, reordered {}, babbled {}",
            c.lost, c.corrupted, c.delayed, c.duplicated, c.reordered, c.babbled
        ),
        None => "-".into(),
    }),
    ("least holding margin", |o| o.metrics.min_holding_margin.map_or_else(|| "-".into(), |m| format!("{m:.3}"))),
    ("least wheel load (N)", |o| o.metrics.min_normal_load_n.map_or_else(|| "-".into(), |n| format!("{n:.0}"))),
    ("safe stop", |o| o.metrics.stop_reason.map_or_else(|| "-".into(), |reason| reason.to_string())),
    ("verdict", |o| {
        if o.passed {
            "PASS".into()
        } else {
            let failed: Vec<&str> = o.verdicts.iter().filter(|v| v.failed()).map(|v| v.name.as_str()).collect();
            format!("FAIL: {}", failed.join(", "))
        }
    }),
];

/// One run: its metrics and each assertion's verdict.
pub fn run_table(outcome: &RunOutcome) -> String {
    let mut text = String::new();
    let _ = writeln!(
        text,
        "## {} (law {}, seed {}, period {} ms)",
        outcome.scenario,
        outcome.law,
        outcome.seed,
        outcome.control_period_s * 1e3
    );
    let width = ROWS.iter().map(|(label, _)| label.chars().count()).max().unwrap_or(0);
    for (label, value) in ROWS {
        let _ = writeln!(text, "  {label:<width$}  {}", value(outcome));
    }
    // Only lockstep runs replay their traffic through the bit-timing model.
    if let Some(ethercat) = &outcome.metrics.ethercat {
        let _ = writeln!(text, "  {}", ethercat_line(ethercat, outcome.control_period_s));
    } else if outcome.metrics.bus.bitrate_bps > 0 {
        let _ = writeln!(text, "  {}", bus_line(&outcome.metrics.bus, outcome.control_period_s));
    }
    for verdict in &outcome.verdicts {
        let status = verdict.status();
        let detail = match (verdict.value, verdict.limit) {
            (Some(value), Some(limit)) => format!("{value:.6} ≤ {limit}"),
            (None, Some(limit)) => format!("not measured ≤ {limit}"),
            (Some(value), None) => format!("{value:.6}"),
            _ => String::new(),
        };
        let _ = writeln!(text, "  [{status}] {} {detail}", verdict.name);
    }
    text
}

/// What the robot bus's traffic would have cost a real bus, in one line.
pub fn bus_line(bus: &BusLoadMetrics, control_period_s: f64) -> String {
    let lost = bus.arbitration.map_or(0, |a| a.frames_dropped);
    let verdict = if lost > 0 {
        // Arbitrated, the bus delivers late rather than overrunning: the loss is the verdict.
        format!("OVERLOADED: {lost} frames lost to full transmit queues")
    } else if bus.overrun_cycles > 0 {
        format!(
            "OVERLOADED: {} cycles overran the {} ms period (backlog up to {:.1} ms)",
            bus.overrun_cycles,
            control_period_s * 1e3,
            bus.max_backlog_ms
        )
    } else {
        "every cycle fits its period".to_string()
    };
    let arbitrated = bus.arbitration.map_or(String::new(), |a| {
        format!(
            "; arbitrated: {} frames carried, up to {:.0} µs from queue to delivery",
            a.frames_carried, a.max_latency_us
        )
    });
    let model = match bus.model {
        BusModel::Arbitrated => "arbitrated",
        BusModel::Instant => "INSTANT model, frames crossed in no time",
    };
    format!(
        "robot bus ({model}) at {} kbit/s: load {:.0} %, busiest cycle {:.0} %, cycle bus time p50 {:.0} µs / p99 {:.0} µs, SYNC → last TPDO ≤ {:.0} µs; {verdict}; 99 % of cycles would fit their period up to {:.0} Hz{arbitrated}",
        bus.bitrate_bps / 1000,
        bus.load_percent,
        bus.peak_cycle_load_percent,
        bus.cycle_bus_time_p50_us,
        bus.cycle_bus_time_p99_us,
        bus.max_sync_to_last_tpdo_us,
        bus.max_control_rate_hz
    )
}

/// The EtherCAT cycle of a run, in one line: the cyclic frame, its time on the wire against
/// the period, the working counters.
pub fn ethercat_line(ethercat: &EthercatMetrics, control_period_s: f64) -> String {
    let misfits = ethercat.misfits();
    let verdict = if misfits == 0 {
        "every cycle complete".to_string()
    } else {
        format!("WORKING COUNTER: {misfits} cycles short or lost")
    };
    let real_time = ethercat.real_time.map_or(String::new(), |t| {
        format!(
            "; real time: cycle start jitter p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs, the cycle (LRW included) p50 {:.0} µs, p99 {:.0} µs, {} deadlines missed",
            t.start_jitter.p50_us, t.start_jitter.p99_us, t.start_jitter.max_us, t.compute.p50_us, t.compute.p99_us, t.deadline_misses
        )
    });
    let sync0 = ethercat.sync0.map_or(String::new(), |s| {
        format!(
            "; SYNC0 → outputs applied {:.0} µs after their LRW (p50; max {:.0} µs), {} SYNC0s without new outputs, {} outputs overwritten",
            s.margin_p50_us, s.margin_max_us, s.without_new_outputs, s.overwritten
        )
    });
    format!(
        "robot bus (EtherCAT, {}): cycle frame {} bytes, {:.1} µs round trip on the wire ({:.1} % of the {} ms period); {} cycles complete, {} short, {} lost, {} frames in all; {verdict}{sync0}{real_time}",
        ethercat.link.describe(),
        ethercat.cycle_frame_bytes,
        ethercat.cycle_frame_round_trip_us,
        ethercat.cycle_frame_round_trip_us / (control_period_s * 1e6) * 100.0,
        control_period_s * 1e3,
        ethercat.cycles_complete,
        ethercat.cycles_short_wkc,
        ethercat.cycles_lost,
        ethercat.frames
    )
}

/// A short verdict for a table cell.
fn verdict_cell(outcome: &RunOutcome) -> String {
    let failed = outcome.verdicts.iter().filter(|v| v.failed()).count();
    match (failed, outcome.metrics.diverged) {
        (0, _) => "PASS".into(),
        (_, true) => format!("FAIL {failed}/{} (diverged)", outcome.verdicts.len()),
        _ => format!("FAIL {failed}/{}", outcome.verdicts.len()),
    }
}

/// Several laws side by side on one scenario, as a Markdown table.
pub fn compare_table(scenario: &str, outcomes: &[RunOutcome]) -> String {
    let mut text = String::new();
    let _ = writeln!(text, "### {scenario}\n");
    let _ = write!(text, "| |");
    for outcome in outcomes {
        let _ = write!(text, " {} |", outcome.law);
    }
    let _ = write!(text, "\n|---|");
    for _ in outcomes {
        let _ = write!(text, "---|");
    }
    text.push('\n');
    for (label, value) in ROWS {
        let _ = write!(text, "| {label} |");
        for outcome in outcomes {
            let cell = if *label == "verdict" { verdict_cell(outcome) } else { value(outcome) };
            let _ = write!(text, " {} |", cell.replace('|', "\\|"));
        }
        text.push('\n');
    }
    text
}

/// A real-time run's timing, a line per core.
pub fn timing_lines(timing: &crate::run::RealTimeFigures) -> String {
    let line = |name: &str, t: &cmor_realtime::TimingFigures| {
        format!(
            "  {name:<10} start jitter p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs; compute p50 {:.0} µs, p99 {:.0} µs; {} deadline misses in {} cycles; {:.0} frames/s sent\n",
            t.start_jitter.p50_us,
            t.start_jitter.p99_us,
            t.start_jitter.p999_us,
            t.start_jitter.max_us,
            t.compute.p50_us,
            t.compute.p99_us,
            t.deadline_misses,
            t.cycles,
            t.frames_sent_per_s
        )
    };
    let latency = |name: &str, p: &cmor_realtime::Percentiles| {
        format!(
            "  {name}: p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs\n",
            p.p50_us, p.p99_us, p.p999_us, p.max_us
        )
    };
    line("controller", &timing.controller)
        + &line("emulator", &timing.emulator)
        + &latency("SYNC → last drive TPDO on the bus", &timing.sync_to_last_tpdo)
        + &latency("RPDO → applied in the emulator", &timing.rpdo_to_applied)
}
