//! `report.html` of a recorded run, and the comparison page of `harness compare`: SVG plots
//! drawn from the run's MCAP file, the metrics table and each assertion's verdict. The page is
//! one self-contained file (inline SVG and CSS, no script, no CDN) that opens offline.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Duration;

use cmor_recorder::messages::{
    AdhesionMargin, CycleTiming, MagnetForces, PoseInFrame, Slip, TrackingError, Wheels, planar,
};
use cmor_recorder::topics::Topic;
use cmor_recorder::{RecordingInfo, stream_recording};
use maud::{DOCTYPE, Markup, PreEscaped, html};
use plotters::prelude::*;
use prost::Message as _;

use crate::plot_series::{LogHistogram, MinMaxSeries, PathSeries};
use crate::recording::MCAP_FILE;
use cmor_bus::BusLoadMetrics;

/// The report's file name in a run's folder.
pub const REPORT_FILE: &str = "report.html";
/// Each plot's drawing size: it is shown one per row at the page's full width (its SVG scales
/// with its viewBox), so this sets the proportions and the text size against the lines.
const PLOT_SIZE: (u32, u32) = (1200, 420);
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Why a report could not be written. (Each variant's fields are what its message says.)
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum ReportError {
    #[error(transparent)]
    Recording(#[from] cmor_recorder::RecordError),
    #[error("{path}: {reason}")]
    Result { path: PathBuf, reason: String },
    #[error("plot `{plot}`: {reason}")]
    Plot { plot: String, reason: String },
    #[error("{path}: {source}")]
    Write { path: PathBuf, source: std::io::Error },
}

/// A run's recorded signals, as the plots need them: decimated while the recording streams
/// past once ([`crate::plot_series`]), so a report's memory does not grow with the run.
struct RunSignals {
    label: String,
    reference: Vec<(f64, f64)>,
    truth: Vec<(f64, f64)>,
    estimate: Vec<(f64, f64)>,
    position_error_mm: Vec<(f64, f64)>,
    heading_error_rad: Vec<(f64, f64)>,
    p_hat: Vec<(f64, f64)>,
    p_true: Vec<(f64, f64)>,
    /// Set-points and speeds, each a named series.
    wheels: Vec<(String, Vec<(f64, f64)>)>,
    /// Each force sensor's total, named by its wheel.
    adhesion: Vec<(String, Vec<(f64, f64)>)>,
    /// The physical plant's holding margin; empty behind the kinematic plant.
    holding_margin: Vec<(f64, f64)>,
    compute_us: LogHistogram,
    /// What the recording says about itself: metadata, damage, where it was cut.
    info: RecordingInfo,
}

/// The series while the recording streams past.
#[derive(Default)]
struct Accumulators {
    reference: PathSeries,
    truth: PathSeries,
    estimate: PathSeries,
    position_error_mm: MinMaxSeries,
    heading_error_rad: MinMaxSeries,
    p_hat: MinMaxSeries,
    p_true: MinMaxSeries,
    /// In the order of [`WHEEL_SERIES`].
    wheels: [MinMaxSeries; 6],
    adhesion: Vec<(String, MinMaxSeries)>,
    holding_margin: MinMaxSeries,
    compute_us: LogHistogram,
}

const WHEEL_SERIES: [&str; 6] = [
    "right commanded",
    "front-right actual",
    "rear-right actual",
    "left commanded",
    "front-left actual",
    "rear-left actual",
];

impl Accumulators {
    fn message(&mut self, topic: &str, at: Duration, body: &[u8]) -> Result<(), prost::DecodeError> {
        let t = at.as_secs_f64();
        let pose = |path: &mut PathSeries| -> Result<(), prost::DecodeError> {
            let (x_m, y_m, _) = planar(&PoseInFrame::decode(body)?);
            path.push(x_m, y_m);
            Ok(())
        };
        match topic {
            _ if topic == Topic::ReferencePose.name() => pose(&mut self.reference)?,
            _ if topic == Topic::TruePose.name() => pose(&mut self.truth)?,
            _ if topic == Topic::EstimatedPose.name() => pose(&mut self.estimate)?,
            _ if topic == Topic::TrackingError.name() => {
                let error = TrackingError::decode(body)?;
                self.position_error_mm.push(t, error.true_position_error_m * 1e3);
                self.heading_error_rad.push(t, error.true_heading_error_rad);
            }
            _ if topic == Topic::Slip.name() => {
                let slip = Slip::decode(body)?;
                self.p_hat.push(t, slip.p_hat);
                self.p_true.push(t, slip.p_true);
            }
            _ if topic == Topic::Wheels.name() => {
                let w = Wheels::decode(body)?;
                let actual = |i: usize| w.actual_rad_s.get(i).copied().unwrap_or(f64::NAN);
                let values =
                    [w.commanded_right_rad_s, actual(1), actual(2), w.commanded_left_rad_s, actual(0), actual(3)];
                for (series, value) in self.wheels.iter_mut().zip(values) {
                    series.push(t, value);
                }
            }
            _ if topic == Topic::Adhesion.name() => {
                let forces = MagnetForces::decode(body)?;
                let wheel = forces.wheel().label();
                let index = match self.adhesion.iter().position(|(known, _)| known == wheel) {
                    Some(index) => index,
                    None => {
                        self.adhesion.push((wheel.to_string(), MinMaxSeries::default()));
                        self.adhesion.len() - 1
                    }
                };
                self.adhesion[index].1.push(t, forces.total_n);
            }
            _ if topic == Topic::AdhesionMargin.name() => {
                let margin = AdhesionMargin::decode(body)?;
                self.holding_margin.push(t, margin.holding_margin);
            }
            _ if topic == Topic::Timing.name() => {
                let timing = CycleTiming::decode(body)?;
                self.compute_us.push(timing.compute_us);
            }
            _ => {}
        }
        Ok(())
    }
}

impl RunSignals {
    /// Stream the recording at `path` once.
    fn read(path: &Path, label: String) -> Result<Self, ReportError> {
        let mut series = Accumulators::default();
        let mut first_error = None;
        let mut index: BTreeMap<String, usize> = BTreeMap::new();
        let info = stream_recording(path, |topic, at, body| {
            let count = match index.get_mut(topic) {
                Some(count) => count,
                None => index.entry(topic.to_string()).or_default(),
            };
            if first_error.is_none()
                && let Err(source) = series.message(topic, at, body)
            {
                first_error = Some(cmor_recorder::RecordError::Message {
                    path: path.to_path_buf(),
                    topic: topic.to_string(),
                    index: *count,
                    source,
                });
            }
            *count += 1;
        })?;
        if let Some(error) = first_error {
            return Err(error.into());
        }
        Ok(Self {
            label,
            reference: series.reference.points(),
            truth: series.truth.points(),
            estimate: series.estimate.points(),
            position_error_mm: series.position_error_mm.points(),
            heading_error_rad: series.heading_error_rad.points(),
            p_hat: series.p_hat.points(),
            p_true: series.p_true.points(),
            wheels: WHEEL_SERIES.iter().zip(&series.wheels).map(|(name, s)| (name.to_string(), s.points())).collect(),
            adhesion: series.adhesion.iter().map(|(wheel, s)| (format!("{wheel} total"), s.points())).collect(),
            holding_margin: series.holding_margin.points(),
            compute_us: series.compute_us,
            info,
        })
    }
}

fn plot_error(plot: &str) -> impl Fn(String) -> ReportError + '_ {
    move |reason| ReportError::Plot { plot: plot.to_string(), reason }
}

fn bounds(series: &[&[(f64, f64)]]) -> (Range<f64>, Range<f64>) {
    let mut x = (f64::INFINITY, f64::NEG_INFINITY);
    let mut y = (f64::INFINITY, f64::NEG_INFINITY);
    for &(px, py) in series.iter().flat_map(|s| s.iter()) {
        if px.is_finite() && py.is_finite() {
            x = (x.0.min(px), x.1.max(px));
            y = (y.0.min(py), y.1.max(py));
        }
    }
    let widen = |(lo, hi): (f64, f64)| {
        if !lo.is_finite() {
            return -1.0..1.0;
        }
        let margin = ((hi - lo) * 0.05).max(1e-9);
        (lo - margin)..(hi + margin)
    };
    (widen(x), widen(y))
}

/// An SVG line plot of named series.
fn line_plot(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[(String, &[(f64, f64)])],
    equal_axes: bool,
) -> Result<String, ReportError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, PLOT_SIZE).into_drawing_area();
        let err = plot_error(title);
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let slices: Vec<&[(f64, f64)]> = series.iter().map(|(_, s)| *s).collect();
        let (mut xr, mut yr) = bounds(&slices);
        if equal_axes {
            // Same metres per pixel on both axes, so a circle looks like one.
            let plot_w = f64::from(PLOT_SIZE.0 - 95);
            let plot_h = f64::from(PLOT_SIZE.1 - 100);
            let scale = ((xr.end - xr.start) / plot_w).max((yr.end - yr.start) / plot_h);
            let (cx, cy) = ((xr.start + xr.end) / 2.0, (yr.start + yr.end) / 2.0);
            xr = (cx - scale * plot_w / 2.0)..(cx + scale * plot_w / 2.0);
            yr = (cy - scale * plot_h / 2.0)..(cy + scale * plot_h / 2.0);
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(75)
            .build_cartesian_2d(xr, yr)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (index, (name, points)) in series.iter().enumerate() {
            let color = PALETTE[index % PALETTE.len()];
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()),
                    color.stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
        }
        if equal_axes && let Some(start) = series.first().and_then(|(_, s)| s.first()) {
            chart
                .draw_series(std::iter::once(Circle::new(*start, 5, BLACK.filled())))
                .map_err(|e| err(e.to_string()))?
                .label("start")
                .legend(|(x, y)| Circle::new((x + 9, y), 4, BLACK.filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(200, 200, 200))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

fn histogram_plot(title: &str, x_label: &str, values: &LogHistogram) -> Result<String, ReportError> {
    let mut svg = String::new();
    {
        let err = plot_error(title);
        let root = SVGBackend::with_string(&mut svg, PLOT_SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        // Up to the 99.9th percentile: one descheduled cycle should not flatten the rest.
        let top = values.quantile(0.999).unwrap_or(1.0).max(1e-3);
        const BINS: usize = 60;
        let width = top / BINS as f64;
        let counts = values.linear(top, BINS);
        let max_count = counts.iter().copied().max().unwrap_or(1).max(1);
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(10)
            .x_label_area_size(45)
            .y_label_area_size(75)
            .build_cartesian_2d(0.0..top, 0u64..max_count + max_count / 10 + 1)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("cycles")
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(i, &count)| {
                let x0 = i as f64 * width;
                Rectangle::new([(x0, 0), (x0 + width, count)], PALETTE[0].filled())
            }))
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    Ok(svg)
}

pub(crate) const STYLE: &str = "body{font-family:sans-serif;margin:24px;max-width:1600px;color:#222}\
h1{font-size:22px}h2{font-size:18px;margin-top:28px}\
table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;font-size:13px}\
th{background:#f3f3f3}.pass{color:#1a7f37;font-weight:bold}.fail{color:#c62828;font-weight:bold}\
.plots{display:grid;grid-template-columns:1fr;gap:14px}.plot{border:1px solid #ddd;margin:0}\
.plot svg{display:block;width:100%;height:auto}.warn{background:#fff3cd;padding:8px}";

/// A whole page: every text put into it is escaped by the template; only the style sheet and
/// the plots' SVG (plotters' output) go in as they are.
pub(crate) fn page(title: &str, body: Markup) -> String {
    html! {
        (DOCTYPE)
        html lang="en" {
            head { meta charset="utf-8"; title { (title) } style { (PreEscaped(STYLE)) } }
            body { (body) }
        }
    }
    .into_string()
}

fn figure(svg: &str, id: &str) -> Markup {
    html! { figure.plot id=(id) { (PreEscaped(svg)) } }
}

/// `pass` / `fail` as a table cell's class, and the word shown.
fn verdict_cell(passed: bool) -> (&'static str, &'static str) {
    if passed { ("pass", "PASS") } else { ("fail", "FAIL") }
}

/// The metrics and verdicts of result.json as HTML tables.
fn result_tables(result: &serde_json::Value) -> Markup {
    let verdicts = result["verdicts"].as_array().map(Vec::as_slice).unwrap_or_default();
    let mut flat: Vec<(String, &serde_json::Value)> = Vec::new();
    if let Some(metrics) = result["metrics"].as_object() {
        for (name, value) in metrics {
            match value.as_object() {
                Some(group) => flat.extend(group.iter().map(|(key, inner)| (format!("{name}.{key}"), inner))),
                None => flat.push((name.clone(), value)),
            }
        }
    }
    let shown = |value: &serde_json::Value| match value {
        serde_json::Value::Number(n) => n
            .as_f64()
            .map_or_else(|| n.to_string(), |x| if x.fract() == 0.0 { format!("{x}") } else { format!("{x:.6}") }),
        serde_json::Value::Null => "–".into(),
        other => other.to_string().trim_matches('"').to_string(),
    };
    html! {
        h2 { "Assertions" }
        table id="verdicts" {
            tr { th { "assertion" } th { "measured" } th { "limit" } th { "verdict" } }
            @for v in verdicts {
                @let passed = v["passed"].as_bool().unwrap_or(false);
                // A verdict told but not judged (the bus on the instant model) carries `judged: false`.
                @let judged = v["judged"].as_bool().unwrap_or(true);
                tr {
                    td { (v["name"].as_str().unwrap_or("?")) }
                    td { (v["value"].as_f64().map_or_else(|| "–".into(), |x| format!("{x:.6}"))) }
                    td { (v["limit"].as_f64().map_or_else(|| "–".into(), |x| format!("{x}"))) }
                    @if judged {
                        td class=(verdict_cell(passed).0) { (if passed { "pass" } else { "FAIL" }) }
                    } @else {
                        td { (if passed { "not judged: holds" } else { "not judged: fails" }) }
                    }
                }
            }
        }
        h2 { "Metrics" }
        table id="metrics" {
            tr { th { "metric" } th { "value" } }
            @for (name, value) in &flat { tr { td { (name) } td { (shown(value)) } } }
        }
    }
}

fn read_result(dir: &Path) -> Result<serde_json::Value, ReportError> {
    let path = dir.join("result.json");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| ReportError::Result { path: path.clone(), reason: e.to_string() })?;
    serde_json::from_str(&text).map_err(|e| ReportError::Result { path, reason: e.to_string() })
}

fn as_refs(series: &[(String, Vec<(f64, f64)>)]) -> Vec<(String, &[(f64, f64)])> {
    series.iter().map(|(name, points)| (name.clone(), points.as_slice())).collect()
}

/// Write `report.html` into a recorded run's folder; returns its path.
pub fn write_report(dir: &Path) -> Result<PathBuf, ReportError> {
    let signals = RunSignals::read(&dir.join(MCAP_FILE), String::new())?;
    let recording = &signals.info;
    // A run killed outright leaves its recording (valid up to its last chunk) but no result:
    // the report is then drawn from the recording alone.
    let result_path = dir.join("result.json");
    let result = if result_path.exists() { Some(read_result(dir)?) } else { None };
    let entry = |key: &str| recording.metadata_entry("run", key).unwrap_or("?").to_string();
    let name = recording.metadata_entry("scenario", "name").unwrap_or("run").to_string();
    let title = match &result {
        Some(result) => {
            format!("{} — law {}", result["scenario"].as_str().unwrap_or(&name), result["law"].as_str().unwrap_or("?"))
        }
        None => format!("{name} — law {}", entry("law")),
    };
    let recorded_until_s = recording.last_time.as_secs_f64();
    let headline = match &result {
        Some(result) => {
            let (class, word) = verdict_cell(result["passed"].as_bool().unwrap_or(false));
            html! {
                p {
                    "Verdict: " span class=(class) id="verdict" { (word) }
                    (format!(
                        " · seed {} · control period {} s · simulated {:.3} s of {} s",
                        result["seed"],
                        result["control_period_s"],
                        result["simulated_s"].as_f64().unwrap_or(0.0),
                        result["duration_s"],
                    ))
                }
            }
        }
        None => html! {
            p.warn id="cut-short" {
                (format!(
                    "Cut short at t = {recorded_until_s:.3} s of {} s: the run left no result (it was killed); \
                     no verdict. What follows is what its recording holds.",
                    entry("duration_s")
                ))
            }
            p {
                "Verdict: " span.fail id="verdict" { "NONE" }
                (format!(" · seed {} · control period {} s", entry("seed"), entry("control_period_s")))
            }
        },
    };
    let result = result.unwrap_or(serde_json::Value::Null);
    let period_s = result["control_period_s"].as_f64().unwrap_or(f64::NAN);
    let ethercat = serde_json::from_value::<crate::metrics::EthercatMetrics>(result["metrics"]["ethercat"].clone())
        .ok()
        .map(|ethercat| (ethercat.misfits() > 0, crate::report::ethercat_line(&ethercat, period_s)));
    let bus = ethercat.or_else(|| {
        serde_json::from_value::<BusLoadMetrics>(result["metrics"]["bus"].clone())
            .ok()
            .filter(|bus| bus.bitrate_bps > 0)
            .map(|bus| (bus.overrun_cycles > 0, crate::report::bus_line(&bus, period_s)))
    });
    let mut figures = vec![
        figure(
            &line_plot(
                "Trajectory in the plane",
                "x (m)",
                "y (m)",
                &[
                    ("reference".into(), &signals.reference),
                    ("true".into(), &signals.truth),
                    ("estimate".into(), &signals.estimate),
                ],
                true,
            )?,
            "plot-trajectory",
        ),
        figure(
            &line_plot(
                "Position error (true vs reference)",
                "t (s)",
                "error (mm)",
                &[("|position error|".into(), &signals.position_error_mm)],
                false,
            )?,
            "plot-position-error",
        ),
        figure(
            &line_plot(
                "Heading error (true vs reference)",
                "t (s)",
                "error (rad)",
                &[("heading error".into(), &signals.heading_error_rad)],
                false,
            )?,
            "plot-heading-error",
        ),
        figure(
            &line_plot(
                "Slip parameter",
                "t (s)",
                "p",
                &[("estimate p̂".into(), &signals.p_hat), ("true p".into(), &signals.p_true)],
                false,
            )?,
            "plot-slip",
        ),
    ];
    figures
        .push(figure(&line_plot("Wheel speeds", "t (s)", "rad/s", &as_refs(&signals.wheels), false)?, "plot-wheels"));
    figures.push(figure(
        &line_plot("Magnet forces per wheel", "t (s)", "N", &as_refs(&signals.adhesion), false)?,
        "plot-adhesion",
    ));
    if !signals.holding_margin.is_empty() {
        figures.push(figure(
            &line_plot(
                "Holding margin (1 − friction needed / available; < 0 slides)",
                "t (s)",
                "margin",
                &[("holding margin".into(), &signals.holding_margin)],
                false,
            )?,
            "plot-margin",
        ));
    }
    figures.push(figure(
        &histogram_plot("Cycle compute time", "µs per cycle (wall clock)", &signals.compute_us)?,
        "plot-timing",
    ));
    let body = html! {
        h1 { (title) }
        (headline)
        @if let Some((overrun, line)) = &bus {
            @if *overrun { p.warn id="bus" { (line) } } @else { p id="bus" { (line) } }
        }
        @if let Some(reason) = &recording.truncated { p.warn { "The recording is incomplete: " (reason) } }
        @for damage in &recording.damage { p.warn { "The recording is damaged " (damage.to_string()) ": skipped" } }
        div.plots { @for plot in &figures { (plot) } }
        (result_tables(&result))
        p {
            "Recording: " code { (MCAP_FILE) }
            (format!(" ({} messages on {} topics). Scenario ", recording.messages(), recording.topic_counts.len()))
            code { (result["source"].as_str().unwrap_or("?")) } "."
        }
    };
    let path = dir.join(REPORT_FILE);
    crate::files::write_whole(&path, page(&title, body))
        .map_err(|source| ReportError::Write { path: path.clone(), source })?;
    Ok(path)
}

/// One page overlaying several recorded runs of the same scenario (one per law).
pub fn write_comparison(run_dirs: &[PathBuf], page_path: &Path) -> Result<(), ReportError> {
    let mut runs = Vec::new();
    let mut results = Vec::new();
    for dir in run_dirs {
        let result = read_result(dir)?;
        let label = result["law"].as_str().unwrap_or("?").to_string();
        runs.push(RunSignals::read(&dir.join(MCAP_FILE), label)?);
        results.push(result);
    }
    let scenario = results.first().and_then(|r| r["scenario"].as_str()).unwrap_or("comparison").to_string();
    let title = format!("{scenario} — {}", runs.iter().map(|r| r.label.as_str()).collect::<Vec<_>>().join(" vs "));
    let mut figures = Vec::new();
    let mut trajectory: Vec<(String, &[(f64, f64)])> = Vec::new();
    if let Some(first) = runs.first() {
        trajectory.push(("reference".into(), &first.reference));
    }
    trajectory.extend(runs.iter().map(|r| (r.label.clone(), r.truth.as_slice())));
    figures
        .push(figure(&line_plot("Trajectory in the plane", "x (m)", "y (m)", &trajectory, true)?, "plot-trajectory"));
    let errors: Vec<(String, &[(f64, f64)])> =
        runs.iter().map(|r| (r.label.clone(), r.position_error_mm.as_slice())).collect();
    figures.push(figure(&line_plot("Position error", "t (s)", "error (mm)", &errors, false)?, "plot-position-error"));
    let heading: Vec<(String, &[(f64, f64)])> =
        runs.iter().map(|r| (r.label.clone(), r.heading_error_rad.as_slice())).collect();
    figures.push(figure(&line_plot("Heading error", "t (s)", "error (rad)", &heading, false)?, "plot-heading-error"));
    let mut slip: Vec<(String, &[(f64, f64)])> =
        runs.iter().map(|r| (format!("{} p̂", r.label), r.p_hat.as_slice())).collect();
    if let Some(first) = runs.first() {
        slip.push(("true p".into(), &first.p_true));
    }
    figures.push(figure(&line_plot("Slip parameter", "t (s)", "p", &slip, false)?, "plot-slip"));
    let rows = [
        "rmse_x_m",
        "rmse_y_m",
        "rmse_heading_rad",
        "max_position_error_m",
        "final_p_hat",
        "final_true_p",
        "guard_fraction",
        "peak_wheel_command_rad_s",
    ];
    let body = html! {
        h1 { (title) }
        div.plots { @for plot in &figures { (plot) } }
        h2 { "Side by side" }
        table id="metrics" {
            tr { th { "metric" } @for run in &runs { th { (run.label) } } }
            @for row in rows {
                tr {
                    td { (row) }
                    @for result in &results {
                        td { (result["metrics"][row].as_f64().map_or_else(|| "–".into(), |x| format!("{x:.6}"))) }
                    }
                }
            }
            tr {
                td { "verdict" }
                @for result in &results {
                    @let (class, word) = verdict_cell(result["passed"].as_bool().unwrap_or(false));
                    td class=(class) { (word) }
                }
            }
        }
    };
    crate::files::write_whole(page_path, page(&title, body))
        .map_err(|source| ReportError::Write { path: page_path.to_path_buf(), source })
}
