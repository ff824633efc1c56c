//! The paper's table 6: RMSE of linear tracking in x and y on each plane, without and with
//! slip estimation, and the improvement — our runs beside the paper's experiment.
//!
//! A plane's cell is the RMS over its runs (the four headings) of each run's RMSE, so every
//! run weighs the same whatever its length.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use cmor_controller::LawKind;
use serde::Serialize;

use crate::run::RunOutcome;

/// The paper's experiment (table 6), RMSE in metres: (tilt °, x without, x with, y without,
/// y with slip consideration).
pub const PAPER_TABLE_6: [(f64, f64, f64, f64, f64); 4] = [
    (0.0, 0.0112, 0.0087, 0.0217, 0.0099),
    (50.0, 0.0283, 0.0067, 0.0247, 0.0138),
    (60.0, 0.0525, 0.0108, 0.0553, 0.0072),
    (90.0, 0.0632, 0.0073, 0.0604, 0.0092),
];

/// One run's place in the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableRun {
    /// The plane's tilt.
    pub tilt_deg: f64,
    /// The law.
    pub law: String,
    /// RMSE of x.
    pub rmse_x_m: f64,
    /// RMSE of y.
    pub rmse_y_m: f64,
    /// Every verdict passed.
    pub passed: bool,
}

impl TableRun {
    /// The place of `outcome`, run on a plane of `tilt_deg`.
    pub fn new(tilt_deg: f64, outcome: &RunOutcome) -> Self {
        Self {
            tilt_deg,
            law: outcome.law.clone(),
            rmse_x_m: outcome.metrics.rmse_x_m,
            rmse_y_m: outcome.metrics.rmse_y_m,
            passed: outcome.passed,
        }
    }
}

/// A law's RMSE on one plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlaneCell {
    /// Mean RMSE of x over the runs.
    pub rmse_x_m: f64,
    /// Mean RMSE of y over the runs.
    pub rmse_y_m: f64,
    /// Runs in the cell.
    pub runs: usize,
}

/// The table: per law, per plane (tilt in tenths of a degree as the key, for ordering).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Table6 {
    /// Law → plane → cell.
    pub cells: BTreeMap<String, BTreeMap<i64, PlaneCell>>,
}

fn tilt_key(tilt_deg: f64) -> i64 {
    (tilt_deg * 10.0).round() as i64
}

fn plane_name(key: i64) -> String {
    match key {
        0 => "HP".into(),
        900 => "VP".into(),
        k if k % 10 == 0 => format!("{}° IP", k / 10),
        k => format!("{:.1}° IP", k as f64 / 10.0),
    }
}

impl Table6 {
    /// The table of `runs`.
    pub fn from_runs(runs: &[TableRun]) -> Self {
        let mut sums: BTreeMap<String, BTreeMap<i64, (f64, f64, usize)>> = BTreeMap::new();
        for run in runs {
            let cell = sums.entry(run.law.clone()).or_default().entry(tilt_key(run.tilt_deg)).or_default();
            cell.0 += run.rmse_x_m * run.rmse_x_m;
            cell.1 += run.rmse_y_m * run.rmse_y_m;
            cell.2 += 1;
        }
        let cells = sums
            .into_iter()
            .map(|(law, planes)| {
                let planes = planes
                    .into_iter()
                    .map(|(key, (x, y, n))| {
                        let n_f = n as f64;
                        (key, PlaneCell { rmse_x_m: (x / n_f).sqrt(), rmse_y_m: (y / n_f).sqrt(), runs: n })
                    })
                    .collect();
                (law, planes)
            })
            .collect();
        Self { cells }
    }

    fn planes(&self) -> Vec<i64> {
        let mut keys: Vec<i64> = self.cells.values().flat_map(|p| p.keys().copied()).collect();
        keys.sort_unstable();
        keys.dedup();
        keys
    }

    /// The table as Markdown, in the paper's layout: x for every plane, then y.
    pub fn markdown(&self) -> String {
        let planes = self.planes();
        let mut text = String::new();
        let _ = write!(text, "| RMSE of linear tracking (mm) |");
        for axis in ["x", "y"] {
            for key in &planes {
                let _ = write!(text, " {axis} {} |", plane_name(*key));
            }
        }
        let _ = write!(text, "\n|---|");
        for _ in 0..2 * planes.len() {
            let _ = write!(text, "---|");
        }
        text.push('\n');
        let mm = |value: Option<f64>| value.map_or_else(|| "–".to_string(), |v| format!("{:.1}", v * 1e3));
        let cell = |law: &str, key: i64, x: bool| {
            self.cells.get(law).and_then(|p| p.get(&key)).map(|c| if x { c.rmse_x_m } else { c.rmse_y_m })
        };
        let ordered: Vec<&String> = LawKind::ALL
            .iter()
            .filter_map(|law| self.cells.get_key_value(law.name()).map(|(k, _)| k))
            .chain(self.cells.keys().filter(|k| k.parse::<LawKind>().is_err()))
            .collect();
        for law in &ordered {
            let _ = write!(text, "| {law} |");
            for x in [true, false] {
                for key in &planes {
                    let _ = write!(text, " {} |", mm(cell(law, *key, x)));
                }
            }
            text.push('\n');
        }
        let without = LawKind::PaperFixedSlip.name();
        for with in [LawKind::Paper.name(), LawKind::Shifted.name(), LawKind::Compensated.name()] {
            if !self.cells.contains_key(with) || !self.cells.contains_key(without) {
                continue;
            }
            let _ = write!(text, "| improvement, {with} over {without} |");
            for x in [true, false] {
                for key in &planes {
                    let value = match (cell(without, *key, x), cell(with, *key, x)) {
                        (Some(a), Some(b)) if a > 0.0 => format!("{:.1} %", 100.0 * (a - b) / a),
                        _ => "–".into(),
                    };
                    let _ = write!(text, " {value} |");
                }
            }
            text.push('\n');
        }
        for (label, with) in [("paper's experiment, without slip", false), ("paper's experiment, with slip", true)] {
            let _ = write!(text, "| {label} |");
            for x in [true, false] {
                for key in &planes {
                    let value = PAPER_TABLE_6.iter().find(|row| tilt_key(row.0) == *key).map(|row| match (x, with) {
                        (true, false) => row.1,
                        (true, true) => row.2,
                        (false, false) => row.3,
                        (false, true) => row.4,
                    });
                    let _ = write!(text, " {} |", mm(value));
                }
            }
            text.push('\n');
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(tilt_deg: f64, law: &str, x: f64, y: f64) -> TableRun {
        TableRun { tilt_deg, law: law.into(), rmse_x_m: x, rmse_y_m: y, passed: true }
    }

    #[test]
    fn a_plane_cell_is_the_rms_of_its_runs_and_improvement_compares_laws() {
        let table = Table6::from_runs(&[
            run(90.0, "paper-fixed-slip", 0.03, 0.04),
            run(90.0, "paper-fixed-slip", 0.04, 0.03),
            run(90.0, "paper", 0.01, 0.01),
        ]);
        let cell = table.cells["paper-fixed-slip"][&900];
        assert!((cell.rmse_x_m - (0.00125f64).sqrt()).abs() < 1e-12 && cell.runs == 2);
        let text = table.markdown();
        assert!(text.contains("| x VP | y VP |"), "{text}");
        // 35.36 mm → 10 mm: 71.7 % better.
        assert!(text.contains("| improvement, paper over paper-fixed-slip | 71.7 % | 71.7 % |"), "{text}");
        assert!(text.contains("| paper's experiment, with slip | 7.3 | 9.2 |"), "{text}");
    }
}
