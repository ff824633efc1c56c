//! The verdicts of a scenario's assertions on a run's metrics. Two verdicts are always given:
//! the run reached tracking without a safe stop (unless the scenario expects one: a fault the
//! supervisor is to stop for), and it did not diverge.

use cmor_bus::BusModel;
use cmor_controller::SupervisorState;
use cmor_scenario::assertions::{Assertions, ExpectedReaction};
use serde::Serialize;

use crate::metrics::Metrics;

/// One assertion's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    /// The assertion's name (`max_rmse_y_m`, `tracked_without_safe_stop`).
    pub name: String,
    /// The limit, as written; `None` for the built-in checks.
    pub limit: Option<f64>,
    /// The measured value; `None` where the run never produced it.
    pub value: Option<f64>,
    /// Whether it held.
    pub passed: bool,
    /// Whether it counts for the run's verdict: `bus_fits` on a bus a scenario set aside
    /// (`[bus] model = "instant"`) is reported, not judged.
    #[serde(skip_serializing_if = "is_true")]
    pub judged: bool,
}

fn is_true(value: &bool) -> bool {
    *value
}

/// The verdicts of `assertions` on a run's metrics.
pub fn verdicts(assertions: &Assertions, metrics: &Metrics) -> Vec<Verdict> {
    let stop_expected = assertions.reaction == Some(ExpectedReaction::SafeStop)
        || assertions.ends_in_safe_stop == Some(true)
        || assertions.max_rest_s.is_some();
    let tracked = metrics.tracking_started_s.is_some() && metrics.stop_reason.is_none();
    let mut verdicts = vec![Verdict {
        name: "no_divergence".into(),
        limit: None,
        value: None,
        passed: !metrics.diverged,
        judged: true,
    }];
    // A run that is to stop is judged by its reaction instead.
    if !stop_expected {
        verdicts.insert(
            0,
            Verdict {
                name: "tracked_without_safe_stop".into(),
                limit: None,
                value: None,
                passed: tracked,
                judged: true,
            },
        );
    }
    let mut at_most = |name: &str, limit: Option<f64>, value: Option<f64>| {
        if let Some(limit) = limit {
            let passed = value.is_some_and(|v| v <= limit);
            verdicts.push(Verdict { name: name.into(), limit: Some(limit), value, passed, judged: true });
        }
    };
    let m = metrics;
    let measured = m.samples > 0;
    let when = |value: f64| measured.then_some(value);
    at_most("max_rmse_x_m", assertions.max_rmse_x_m, when(m.rmse_x_m));
    at_most("max_rmse_y_m", assertions.max_rmse_y_m, when(m.rmse_y_m));
    at_most("max_rmse_xe_m", assertions.max_rmse_xe_m, when(m.rmse_xe_m));
    at_most("max_rmse_ye_m", assertions.max_rmse_ye_m, when(m.rmse_ye_m));
    at_most("max_rmse_heading_rad", assertions.max_rmse_heading_rad, when(m.rmse_heading_rad));
    at_most("max_position_error_m", assertions.max_position_error_m, when(m.max_position_error_m));
    at_most("max_final_position_error_m", assertions.max_final_position_error_m, when(m.final_position_error_m));
    at_most(
        "max_final_heading_error_rad",
        assertions.max_final_heading_error_rad,
        when(m.final_heading_error_rad.abs()),
    );
    at_most("max_final_slip_error", assertions.max_final_slip_error, when(m.final_slip_error));
    at_most("max_guard_cycles", assertions.max_guard_cycles.map(|c| c as f64), when(m.guard_cycles as f64));
    at_most("max_peak_wheel_command_rad_s", assertions.max_peak_wheel_command_rad_s, when(m.peak_wheel_command_rad_s));
    at_most("max_detection_s", assertions.max_detection_s, m.detection_s);
    at_most("max_stop_distance_m", assertions.max_stop_distance_m, m.stop_distance_m);
    at_most("max_slide_m", assertions.max_slide_m, m.slide_after_stop_m);
    at_most("max_rest_s", assertions.max_rest_s, m.at_rest_after_fault_s);
    if let Some(expected) = assertions.recovers {
        let degraded = m.supervisor_events.iter().any(|e| e.state == SupervisorState::Degraded);
        let back = m.supervisor_events.last().is_some_and(|e| e.state == SupervisorState::Tracking);
        let name = if expected { "recovered" } else { "did_not_recover" };
        verdicts.push(Verdict {
            name: name.into(),
            limit: None,
            value: None,
            passed: (degraded && back) == expected,
            judged: true,
        });
    }
    if let Some(expected) = assertions.ends_in_safe_stop {
        let stopped = m.stop_reason.is_some();
        let name = if expected { "ended_in_safe_stop" } else { "ended_without_safe_stop" };
        verdicts.push(Verdict {
            name: name.into(),
            limit: None,
            value: None,
            passed: stopped == expected,
            judged: true,
        });
    }
    if let Some(expected) = assertions.reaction {
        let happened = m.reaction.map_or("none", SupervisorState::name);
        verdicts.push(Verdict {
            name: format!("reaction_{}", expected.name()),
            limit: None,
            value: None,
            passed: happened == expected.name(),
            judged: true,
        });
    }
    // Lockstep accounts for the robot bus (a bitrate); the real-time runners' bus is their own.
    // A scenario on the instant bus has set the bus aside: told, not judged, unless it asks.
    if m.bus.bitrate_bps > 0 {
        let expected = assertions.bus_fits.unwrap_or(true);
        let misfits = m.bus.misfits();
        let name = if expected { "bus_fits" } else { "bus_overloaded" };
        verdicts.push(Verdict {
            name: name.into(),
            limit: expected.then_some(0.0),
            value: Some(misfits as f64),
            passed: (misfits == 0) == expected,
            judged: assertions.bus_fits.is_some() || m.bus.model == BusModel::Arbitrated,
        });
    }
    // Over EtherCAT the bus fits when every cycle's LRW came back complete.
    if let Some(ethercat) = &m.ethercat {
        let expected = assertions.bus_fits.unwrap_or(true);
        let misfits = ethercat.misfits();
        verdicts.push(Verdict {
            name: if expected { "bus_fits" } else { "bus_overloaded" }.into(),
            limit: expected.then_some(0.0),
            value: Some(misfits as f64),
            passed: (misfits == 0) == expected,
            judged: true,
        });
    }
    if let Some(limit) = assertions.min_holding_margin {
        let value = m.min_holding_margin;
        let passed = value.is_some_and(|v| v >= limit);
        verdicts.push(Verdict { name: "min_holding_margin".into(), limit: Some(limit), value, passed, judged: true });
    }
    verdicts
}

impl Verdict {
    /// A judged verdict that did not hold: it fails the run.
    pub fn failed(&self) -> bool {
        self.judged && !self.passed
    }

    /// `name: value (limit) pass|FAIL`, for logs.
    pub fn describe(&self) -> String {
        let value = self.value.map_or_else(|| "–".to_string(), |v| format!("{v:.6}"));
        let limit = self.limit.map_or_else(String::new, |l| format!(" (limit {l})"));
        format!("{}: {value}{limit} {}", self.name, self.status())
    }

    /// `pass`, `FAIL`, or for a verdict told but not judged, `not judged: fails` or `not judged: holds`.
    pub fn status(&self) -> &'static str {
        match (self.judged, self.passed) {
            (true, true) => "pass",
            (true, false) => "FAIL",
            (false, true) => "not judged: holds",
            (false, false) => "not judged: fails",
        }
    }
}
