//! Pass/fail assertions of a scenario (`[assert]`), and their verdicts on a run's metrics.
//! Two verdicts are always given: the run reached tracking without a safe stop, and it did
//! not diverge.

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
        let tracked = metrics.tracking_started_s.is_some() && metrics.stop_reason.is_none();
        let mut verdicts = vec![
            Verdict { name: "tracked_without_safe_stop".into(), limit: None, value: None, passed: tracked },
            Verdict { name: "no_divergence".into(), limit: None, value: None, passed: !metrics.diverged },
        ];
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
