//! Pass/fail assertions of a scenario (`[assert]`), and their verdicts on a run's metrics.
//! Two verdicts are always given: the run reached tracking without a safe stop (unless the
//! scenario expects one: a fault the supervisor is to stop for), and it did not diverge.

use serde::{Deserialize, Serialize};

use crate::metrics::Metrics;

#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Assertions {
    pub max_rmse_x_m: Option<f64>,
    pub max_rmse_y_m: Option<f64>,
    pub max_rmse_xe_m: Option<f64>,
    pub max_rmse_ye_m: Option<f64>,
    pub max_rmse_heading_rad: Option<f64>,
    pub max_position_error_m: Option<f64>,
    pub max_final_position_error_m: Option<f64>,
    pub max_final_heading_error_rad: Option<f64>,
    /// |p̂ − p| / p at the end of the run.
    pub max_final_slip_error: Option<f64>,
    pub max_guard_cycles: Option<u64>,
    pub max_peak_wheel_command_rad_s: Option<f64>,
    /// Physical plant: the holding margin never fell below this.
    pub min_holding_margin: Option<f64>,
    /// The supervisor's first reaction to the fault timeline. With `safe_stop` the built-in
    /// `tracked_without_safe_stop` is not given.
    pub reaction: Option<ExpectedReaction>,
    /// From the first fault's start to the supervisor's reaction.
    pub max_detection_s: Option<f64>,
    /// Path the robot travels after the safe stop.
    pub max_stop_distance_m: Option<f64>,
    /// How far it slides downhill once at rest after the safe stop.
    pub max_slide_m: Option<f64>,
    /// Whether the run ends in a safe stop (the built-in `tracked_without_safe_stop` is then
    /// not given).
    pub ends_in_safe_stop: Option<bool>,
    /// The robot at rest for good within this of the first fault, whoever stopped it (the
    /// drives, when the controller is gone).
    pub max_rest_s: Option<f64>,
    /// After degrading, the supervisor is back to tracking at the end.
    pub recovers: Option<bool>,
}

/// What the supervisor is to do about a scenario's faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ExpectedReaction {
    SafeStop,
    Degraded,
    /// Neither degrade nor stop: the fault is within what the controller rides out.
    None,
}

impl ExpectedReaction {
    fn name(self) -> &'static str {
        match self {
            Self::SafeStop => "safe_stop",
            Self::Degraded => "degraded",
            Self::None => "none",
        }
    }
}

/// One assertion's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Verdict {
    pub name: String,
    /// The limit, as written; `None` for the built-in checks.
    pub limit: Option<f64>,
    /// The measured value; `None` where the run never produced it.
    pub value: Option<f64>,
    pub passed: bool,
}

impl Assertions {
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let limits = [
            ("max_rmse_x_m", self.max_rmse_x_m),
            ("max_rmse_y_m", self.max_rmse_y_m),
            ("max_rmse_xe_m", self.max_rmse_xe_m),
            ("max_rmse_ye_m", self.max_rmse_ye_m),
            ("max_rmse_heading_rad", self.max_rmse_heading_rad),
            ("max_position_error_m", self.max_position_error_m),
            ("max_final_position_error_m", self.max_final_position_error_m),
            ("max_final_heading_error_rad", self.max_final_heading_error_rad),
            ("max_final_slip_error", self.max_final_slip_error),
            ("max_peak_wheel_command_rad_s", self.max_peak_wheel_command_rad_s),
            ("max_detection_s", self.max_detection_s),
            ("max_stop_distance_m", self.max_stop_distance_m),
            ("max_slide_m", self.max_slide_m),
            ("max_rest_s", self.max_rest_s),
        ];
        if let Some(limit) = self.min_holding_margin
            && !(limit <= 1.0 && limit.is_finite())
        {
            return Err(("min_holding_margin", format!("{limit} is not a margin ≤ 1")));
        }
        for (key, limit) in limits {
            if let Some(limit) = limit
                && !(limit >= 0.0 && limit.is_finite())
            {
                return Err((key, format!("{limit} is not a limit ≥ 0")));
            }
        }
        Ok(())
    }

    pub fn check(&self, metrics: &Metrics) -> Vec<Verdict> {
        let stop_expected = self.reaction == Some(ExpectedReaction::SafeStop)
            || self.ends_in_safe_stop == Some(true)
            || self.max_rest_s.is_some();
        let tracked = metrics.tracking_started_s.is_some() && metrics.stop_reason.is_none();
        let mut verdicts =
            vec![Verdict { name: "no_divergence".into(), limit: None, value: None, passed: !metrics.diverged }];
        // A run that is to stop is judged by its reaction instead.
        if !stop_expected {
            verdicts.insert(
                0,
                Verdict { name: "tracked_without_safe_stop".into(), limit: None, value: None, passed: tracked },
            );
        }
        let mut at_most = |name: &str, limit: Option<f64>, value: Option<f64>| {
            if let Some(limit) = limit {
                let passed = value.is_some_and(|v| v <= limit);
                verdicts.push(Verdict { name: name.into(), limit: Some(limit), value, passed });
            }
        };
        let m = metrics;
        let measured = m.samples > 0;
        let when = |value: f64| measured.then_some(value);
        at_most("max_rmse_x_m", self.max_rmse_x_m, when(m.rmse_x_m));
        at_most("max_rmse_y_m", self.max_rmse_y_m, when(m.rmse_y_m));
        at_most("max_rmse_xe_m", self.max_rmse_xe_m, when(m.rmse_xe_m));
        at_most("max_rmse_ye_m", self.max_rmse_ye_m, when(m.rmse_ye_m));
        at_most("max_rmse_heading_rad", self.max_rmse_heading_rad, when(m.rmse_heading_rad));
        at_most("max_position_error_m", self.max_position_error_m, when(m.max_position_error_m));
        at_most("max_final_position_error_m", self.max_final_position_error_m, when(m.final_position_error_m));
        at_most("max_final_heading_error_rad", self.max_final_heading_error_rad, when(m.final_heading_error_rad.abs()));
        at_most("max_final_slip_error", self.max_final_slip_error, when(m.final_slip_error));
        at_most("max_guard_cycles", self.max_guard_cycles.map(|c| c as f64), when(m.guard_cycles as f64));
        at_most("max_peak_wheel_command_rad_s", self.max_peak_wheel_command_rad_s, when(m.peak_wheel_command_rad_s));
        at_most("max_detection_s", self.max_detection_s, m.detection_s);
        at_most("max_stop_distance_m", self.max_stop_distance_m, m.stop_distance_m);
        at_most("max_slide_m", self.max_slide_m, m.slide_after_stop_m);
        at_most("max_rest_s", self.max_rest_s, m.at_rest_after_fault_s);
        if let Some(expected) = self.recovers {
            let degraded = m.supervisor_events.iter().any(|e| e.state == "degraded");
            let back = m.supervisor_events.last().is_some_and(|e| e.state == "tracking");
            let name = if expected { "recovered" } else { "did_not_recover" };
            verdicts.push(Verdict {
                name: name.into(),
                limit: None,
                value: None,
                passed: (degraded && back) == expected,
            });
        }
        if let Some(expected) = self.ends_in_safe_stop {
            let stopped = m.stop_reason.is_some();
            let name = if expected { "ended_in_safe_stop" } else { "ended_without_safe_stop" };
            verdicts.push(Verdict { name: name.into(), limit: None, value: None, passed: stopped == expected });
        }
        if let Some(expected) = self.reaction {
            let happened = m.reaction.as_deref().unwrap_or("none");
            verdicts.push(Verdict {
                name: format!("reaction_{}", expected.name()),
                limit: None,
                value: None,
                passed: happened == expected.name(),
            });
        }
        if let Some(limit) = self.min_holding_margin {
            let value = m.min_holding_margin;
            let passed = value.is_some_and(|v| v >= limit);
            verdicts.push(Verdict { name: "min_holding_margin".into(), limit: Some(limit), value, passed });
        }
        verdicts
    }
}

impl Verdict {
    /// `name: value (limit) pass|FAIL`, for logs.
    pub fn describe(&self) -> String {
        let value = self.value.map_or_else(|| "–".to_string(), |v| format!("{v:.6}"));
        let limit = self.limit.map_or_else(String::new, |l| format!(" (limit {l})"));
        format!("{}: {value}{limit} {}", self.name, if self.passed { "pass" } else { "FAIL" })
    }
}
