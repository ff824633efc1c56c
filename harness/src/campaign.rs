//! Campaigns: many scenario files and their variants, each with one or more laws, run as one
//! job with one verdict. A campaign is a numbered list of runs fixed by its inputs, so it can be
//! split (`--partition K/N` takes every N-th run from the K-th) over machines and the shares
//! merged into the summary a single machine would have written.
//!
//! The summary holds only what the runs decide (no wall times, no host names), so the same
//! campaign gives the same bytes wherever and however split it ran.

use std::collections::BTreeMap;
use std::f64::consts::FRAC_PI_2;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::run::RunOutcome;
use cmor_controller::LawKind;
use cmor_scenario::{self as scenario, ScenarioError, ScenarioVariant};

/// The largest campaign summary read back: a hundred thousand runs are a few tens of megabytes.
const MAX_SUMMARY_BYTES: u64 = 256 << 20;

/// `K/N`: the K-th of N shares, from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Partition {
    /// K.
    pub index: usize,
    /// N.
    pub count: usize,
}

impl Partition {
    /// The whole campaign: 1/1.
    pub const WHOLE: Self = Self { index: 1, count: 1 };

    /// Whether run number `run` (from 0) is in this share.
    pub fn includes(self, run: usize) -> bool {
        run % self.count == self.index - 1
    }
}

impl std::str::FromStr for Partition {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        let (k, n) = text.split_once('/').ok_or_else(|| format!("`{text}` is not K/N (e.g. 2/4)"))?;
        let parse = |s: &str| s.trim().parse::<usize>().map_err(|_| format!("`{text}`: `{s}` is not a whole number"));
        let (index, count) = (parse(k)?, parse(n)?);
        if count == 0 || index == 0 || index > count {
            return Err(format!("`{text}`: K must be in 1..=N and N ≥ 1"));
        }
        Ok(Self { index, count })
    }
}

/// One run of a campaign, before it runs.
#[derive(Debug, Clone)]
pub struct PlannedRun {
    /// Its number in the campaign's plan, from 0.
    pub index: usize,
    /// What it runs.
    pub variant: ScenarioVariant,
}

/// The campaign's scenario files: the files given, and every `*.toml` under the folders given,
/// in name order.
pub fn scenario_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>, CampaignError> {
    let mut files = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut found = Vec::new();
            collect_toml(input, &mut found)?;
            found.sort();
            files.extend(found);
        } else {
            files.push(input.clone());
        }
    }
    if files.is_empty() {
        return Err(CampaignError::Empty { inputs: inputs.to_vec() });
    }
    Ok(files)
}

fn collect_toml(dir: &Path, found: &mut Vec<PathBuf>) -> Result<(), CampaignError> {
    let entries = std::fs::read_dir(dir).map_err(|source| CampaignError::Read { path: dir.to_path_buf(), source })?;
    for entry in entries {
        let path = entry.map_err(|source| CampaignError::Read { path: dir.to_path_buf(), source })?.path();
        if path.is_dir() {
            collect_toml(&path, found)?;
        } else if path.extension().is_some_and(|e| e == "toml") {
            found.push(path);
        }
    }
    Ok(())
}

/// Every run of the campaign, numbered: files in order, their variants, then the laws (the
/// scenario's own when `laws` is empty).
pub fn plan(files: &[PathBuf], laws: &[LawKind]) -> Result<Vec<PlannedRun>, CampaignError> {
    let mut runs = Vec::new();
    for file in files {
        for variant in scenario::load_until(file, &crate::interrupt::STOP)? {
            if laws.is_empty() {
                runs.push(variant);
            } else {
                for law in laws {
                    runs.push(ScenarioVariant { scenario: variant.scenario.with_law(*law), ..variant.clone() });
                }
            }
        }
    }
    Ok(runs.into_iter().enumerate().map(|(index, variant)| PlannedRun { index, variant }).collect())
}

/// A fingerprint of the plan, so that shares of different campaigns are never merged.
pub fn plan_id(runs: &[PlannedRun]) -> String {
    // FNV-1a over each run's name and law: stable across platforms and versions.
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for run in runs {
        for byte in run.variant.name.bytes().chain([0]).chain(run.variant.scenario.controller.law.name().bytes()) {
            hash = (hash ^ u64::from(byte)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    format!("{hash:016x}-{}", runs.len())
}

/// What a campaign keeps of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Its number in the plan.
    pub index: usize,
    /// The run's name.
    pub scenario: String,
    /// Its scenario file.
    pub source: String,
    /// The law it ran with.
    pub law: String,
    /// Its seed.
    pub seed: u64,
    /// Every verdict passed.
    pub passed: bool,
    /// It was stopped for diverging.
    pub diverged: bool,
    /// RMSE of the true x (world frame).
    pub rmse_x_m: f64,
    /// RMSE of the true y (world frame).
    pub rmse_y_m: f64,
    /// Largest position error.
    pub max_position_error_m: f64,
    /// Largest heading error.
    #[serde(default)]
    pub max_heading_error_rad: f64,
    /// Least holding margin (physical plant).
    pub min_holding_margin: Option<f64>,
    /// The kinds of the scenario's fault events, and the supervisor's reaction to them.
    pub faults: Vec<String>,
    /// The supervisor's first reaction after the first fault (`degraded`, `safe_stop`).
    pub reaction: Option<String>,
    /// From the first fault to that reaction.
    pub detection_s: Option<f64>,
    /// Path travelled after the safe stop.
    pub stop_distance_m: Option<f64>,
    /// `name: value (limit) FAIL` of each failed verdict.
    pub failures: Vec<String>,
    /// `name: value (limit) pass|FAIL` of every verdict.
    #[serde(default)]
    pub verdicts: Vec<String>,
}

impl RunSummary {
    /// What the campaign keeps of `outcome`, run number `index` of `variant`.
    pub fn new(index: usize, variant: &ScenarioVariant, outcome: &RunOutcome) -> Self {
        let m = &outcome.metrics;
        let mut faults: Vec<String> = variant.scenario.faults.iter().map(|f| f.name().to_string()).collect();
        faults.dedup();
        Self {
            index,
            scenario: outcome.scenario.clone(),
            source: outcome.source.clone(),
            law: outcome.law.clone(),
            seed: outcome.seed,
            passed: outcome.passed,
            diverged: m.diverged,
            rmse_x_m: m.rmse_x_m,
            rmse_y_m: m.rmse_y_m,
            max_position_error_m: m.max_position_error_m,
            max_heading_error_rad: m.max_heading_error_rad,
            min_holding_margin: m.min_holding_margin,
            faults,
            reaction: m.reaction.map(|r| r.name().to_string()),
            detection_s: m.detection_s,
            stop_distance_m: m.stop_distance_m,
            failures: outcome.verdicts.iter().filter(|v| v.failed()).map(|v| v.describe()).collect(),
            verdicts: outcome.verdicts.iter().map(|v| v.describe()).collect(),
        }
    }

    /// The run as a JUnit test case (a campaign keeps no wall-clock time per run: 0).
    pub fn test_case(&self) -> crate::junit::TestCase {
        let mut failures = self.failures.clone();
        if !self.passed && failures.is_empty() {
            failures.push("the run did not pass".into());
        }
        crate::junit::TestCase {
            classname: self.source.clone(),
            name: format!("{} / {}", self.scenario, self.law),
            time_s: 0.0,
            verdicts: self.verdicts.clone(),
            failures,
        }
    }
}

/// A campaign's (or one share's) results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CampaignSummary {
    /// The plan's identity: its runs' hash and count (shares of one plan merge).
    pub plan_id: String,
    /// Runs in the whole plan.
    pub total_runs: usize,
    /// Which share this is.
    pub partition: Partition,
    /// This share's runs, in plan order.
    pub runs: Vec<RunSummary>,
}

/// Why a campaign could not be planned, read or merged. (Each variant's fields are what its message says.)
#[derive(Debug, thiserror::Error)]
#[allow(missing_docs)]
pub enum CampaignError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("{path}: cannot read: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("no scenario files in {inputs:?}")]
    Empty { inputs: Vec<PathBuf> },
    #[error("{path}: not a campaign summary: {reason}")]
    NotASummary { path: PathBuf, reason: String },
    #[error("{path}: from campaign {found}, the others are from {expected}")]
    OtherCampaign { path: PathBuf, found: String, expected: String },
    #[error("run {index} is in {first} and again in {second}")]
    Duplicate { index: usize, first: PathBuf, second: PathBuf },
    #[error(
        "{path} is share {found} of the campaign, {first} is share {expected}: a campaign is merged from the shares of one split"
    )]
    OtherSplit { path: PathBuf, found: String, first: PathBuf, expected: String },
    #[error("the shares miss runs {missing:?} of {total}")]
    Missing { missing: Vec<usize>, total: usize },
}

impl CampaignSummary {
    /// Runs that did not pass.
    pub fn failed(&self) -> usize {
        self.runs.iter().filter(|r| !r.passed).count()
    }

    /// Join shares into the whole campaign's summary; every run exactly once.
    pub fn merge(shares: &[(PathBuf, CampaignSummary)]) -> Result<Self, CampaignError> {
        let Some((_, first)) = shares.first() else {
            return Err(CampaignError::Missing { missing: Vec::new(), total: 0 });
        };
        let mut runs: BTreeMap<usize, (PathBuf, RunSummary)> = BTreeMap::new();
        let first_path = &shares[0].0;
        for (path, share) in shares {
            if share.partition.count != first.partition.count {
                let split = |p: Partition| format!("{}/{}", p.index, p.count);
                return Err(CampaignError::OtherSplit {
                    path: path.clone(),
                    found: split(share.partition),
                    first: first_path.clone(),
                    expected: split(first.partition),
                });
            }
            if share.plan_id != first.plan_id {
                return Err(CampaignError::OtherCampaign {
                    path: path.clone(),
                    found: share.plan_id.clone(),
                    expected: first.plan_id.clone(),
                });
            }
            for run in &share.runs {
                if let Some((earlier, _)) = runs.get(&run.index) {
                    return Err(CampaignError::Duplicate {
                        index: run.index,
                        first: earlier.clone(),
                        second: path.clone(),
                    });
                }
                runs.insert(run.index, (path.clone(), run.clone()));
            }
        }
        let missing: Vec<usize> = (0..first.total_runs).filter(|i| !runs.contains_key(i)).collect();
        if !missing.is_empty() {
            return Err(CampaignError::Missing { missing, total: first.total_runs });
        }
        Ok(Self {
            plan_id: first.plan_id.clone(),
            total_runs: first.total_runs,
            partition: Partition::WHOLE,
            runs: runs.into_values().map(|(_, run)| run).collect(),
        })
    }

    /// A share's `campaign.json`; the error names the file.
    pub fn read(path: &Path) -> Result<Self, CampaignError> {
        let text = cmor_config_file::text::read_bounded(path, MAX_SUMMARY_BYTES)
            .map_err(|e| CampaignError::NotASummary { path: path.to_path_buf(), reason: e.to_string() })?;
        serde_json::from_str(&text)
            .map_err(|e| CampaignError::NotASummary { path: path.to_path_buf(), reason: e.to_string() })
    }

    /// Per scenario file and law: runs, failures, divergences and heading flips, the median and
    /// 95th percentile of RMSE y over the runs (a Monte-Carlo campaign's figures), the worst
    /// position error and the least holding margin.
    pub fn table(&self) -> String {
        #[derive(Default)]
        struct Row {
            runs: usize,
            failed: usize,
            diverged: usize,
            flipped: usize,
            rmse_y_m: Vec<f64>,
            worst_error_m: f64,
            least_margin: Option<f64>,
        }
        let mut rows: BTreeMap<(String, String), Row> = BTreeMap::new();
        for run in &self.runs {
            let row = rows.entry((run.source.clone(), run.law.clone())).or_default();
            row.runs += 1;
            row.failed += usize::from(!run.passed);
            row.diverged += usize::from(run.diverged);
            row.flipped += usize::from(run.max_heading_error_rad > FRAC_PI_2);
            row.rmse_y_m.push(run.rmse_y_m);
            row.worst_error_m = row.worst_error_m.max(run.max_position_error_m);
            row.least_margin = match (row.least_margin, run.min_holding_margin) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
        }
        let mut text = String::from(
            "| scenario file | law | runs | failed | diverged | heading flips | RMSE y p50 / p95 (mm) | worst position error (mm) | least holding margin |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        for ((source, law), row) in &mut rows {
            let margin = row.least_margin.map_or_else(|| "-".into(), |m| format!("{m:.3}"));
            let (p50, p95) = (percentile(&mut row.rmse_y_m, 0.5), percentile(&mut row.rmse_y_m, 0.95));
            let _ = writeln!(
                text,
                "| {source} | {law} | {} | {} | {} | {} | {:.1} / {:.1} | {:.1} | {margin} |",
                row.runs,
                row.failed,
                row.diverged,
                row.flipped,
                p50 * 1e3,
                p95 * 1e3,
                row.worst_error_m * 1e3
            );
        }
        #[derive(Default)]
        struct FaultRow<'a> {
            runs: usize,
            failed: usize,
            worst_detection_s: Option<f64>,
            worst_stop_distance_m: Option<f64>,
            reactions: BTreeMap<&'a str, usize>,
        }
        let mut by_fault: BTreeMap<&str, FaultRow> = BTreeMap::new();
        for run in &self.runs {
            for kind in &run.faults {
                let row = by_fault.entry(kind).or_default();
                row.runs += 1;
                row.failed += usize::from(!run.passed);
                row.worst_detection_s = max_of(row.worst_detection_s, run.detection_s);
                row.worst_stop_distance_m = max_of(row.worst_stop_distance_m, run.stop_distance_m);
                *row.reactions.entry(run.reaction.as_deref().unwrap_or("none")).or_default() += 1;
            }
        }
        if !by_fault.is_empty() {
            text.push_str("\n| fault kind | runs | failed | reactions | worst detection (ms) | worst stop distance (mm) |\n|---|---|---|---|---|---|\n");
            let ms = |v: Option<f64>| v.map_or_else(|| "-".into(), |v| format!("{:.0}", v * 1e3));
            for (kind, row) in &by_fault {
                let reactions: Vec<String> = row.reactions.iter().map(|(r, n)| format!("{r} ×{n}")).collect();
                let _ = writeln!(
                    text,
                    "| {kind} | {} | {} | {} | {} | {} |",
                    row.runs,
                    row.failed,
                    reactions.join(", "),
                    ms(row.worst_detection_s),
                    ms(row.worst_stop_distance_m)
                );
            }
        }
        for run in self.runs.iter().filter(|r| !r.passed) {
            let _ = writeln!(text, "FAIL #{} {} ({}): {}", run.index, run.scenario, run.law, run.failures.join("; "));
        }
        text
    }
}

/// The nearest-rank percentile `q` of `values` (NaN last; 0 for none).
fn percentile(values: &mut [f64], q: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
    values[rank - 1]
}

impl CampaignSummary {
    /// The summary as a page that opens offline: the tables of [`CampaignSummary::table`].
    pub fn html(&self) -> String {
        /// A line of the Markdown summary: a table row (its cells), or a paragraph.
        enum Block<'a> {
            Table(Vec<Vec<&'a str>>),
            Paragraph(&'a str),
        }
        let text = self.table();
        let mut blocks: Vec<Block> = Vec::new();
        // Any other line, a blank one too, ends a table: the next row heads a new one.
        let mut in_table = false;
        for line in text.lines() {
            if line.starts_with('|') {
                let cells: Vec<&str> = line.trim().trim_matches('|').split('|').map(str::trim).collect();
                if cells.iter().all(|c| c.chars().all(|ch| ch == '-')) {
                    continue;
                }
                match blocks.last_mut() {
                    Some(Block::Table(rows)) if in_table => rows.push(cells),
                    _ => blocks.push(Block::Table(vec![cells])),
                }
                in_table = true;
            } else {
                in_table = false;
                if !line.trim().is_empty() {
                    blocks.push(Block::Paragraph(line));
                }
            }
        }
        let failed = self.failed();
        let verdict = if failed == 0 { "PASS".to_string() } else { format!("FAIL ({failed} runs)") };
        let title = format!("campaign {}", self.plan_id);
        let body = maud::html! {
            h1 { "Campaign " (self.plan_id) ": " (verdict) }
            p { (format!("{} of {} runs (share {}/{}).", self.runs.len(), self.total_runs, self.partition.index, self.partition.count)) }
            @for block in &blocks {
                @match block {
                    Block::Table(rows) => table {
                        @for (i, row) in rows.iter().enumerate() {
                            tr { @for cell in row { @if i == 0 { th { (cell) } } @else { td { (cell) } } } }
                        }
                    },
                    Block::Paragraph(line) => @if line.starts_with("FAIL") { p.fail { (line) } } @else { p { (line) } },
                }
            }
        };
        crate::report_html::page(&title, body)
    }
}

fn max_of(kept: Option<f64>, value: Option<f64>) -> Option<f64> {
    match (kept, value) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn partitions_cover_every_run_exactly_once() {
        let shares: Vec<Partition> = (1..=3).map(|k| format!("{k}/3").parse().unwrap()).collect();
        for run in 0..10 {
            assert_eq!(shares.iter().filter(|p| p.includes(run)).count(), 1, "run {run}");
        }
    }

    #[test]
    fn a_bad_partition_says_what_is_wrong() {
        assert!("0/3".parse::<Partition>().unwrap_err().contains("1..=N"));
        assert!("2".parse::<Partition>().unwrap_err().contains("K/N"));
        assert!("a/3".parse::<Partition>().unwrap_err().contains("whole number"));
    }

    fn summary(partition: Partition, indices: &[usize]) -> CampaignSummary {
        CampaignSummary {
            plan_id: "p".into(),
            total_runs: 3,
            partition,
            runs: indices
                .iter()
                .map(|&index| RunSummary {
                    index,
                    scenario: format!("s{index}"),
                    source: "a.toml".into(),
                    law: "shifted".into(),
                    seed: 1,
                    passed: true,
                    diverged: false,
                    rmse_x_m: 0.001,
                    rmse_y_m: 0.002,
                    max_position_error_m: 0.003,
                    max_heading_error_rad: 0.01,
                    min_holding_margin: None,
                    faults: Vec::new(),
                    reaction: None,
                    detection_s: None,
                    stop_distance_m: None,
                    failures: Vec::new(),
                    verdicts: Vec::new(),
                })
                .collect(),
        }
    }

    #[test]
    fn the_table_gives_the_median_and_95th_percentile_of_rmse_y_and_counts_heading_flips() {
        let mut campaign = summary(Partition { index: 1, count: 1 }, &(0..20).collect::<Vec<_>>());
        for run in &mut campaign.runs {
            run.rmse_y_m = (run.index + 1) as f64 * 1e-3;
        }
        campaign.runs[3].max_heading_error_rad = 3.0;
        let table = campaign.table();
        // Nearest rank of 20 runs of 1…20 mm: the 10th and the 19th.
        assert!(table.contains("| a.toml | shifted | 20 | 0 | 0 | 1 | 10.0 / 19.0 |"), "{table}");
    }

    #[test]
    fn the_page_holds_every_run_row_and_the_verdict() {
        let mut whole = summary(Partition::WHOLE, &[0, 1, 2]);
        whole.runs[1].passed = false;
        whole.runs[1].failures.push("max_rmse_y_m: 0.02 (limit 0.01) FAIL".into());
        // A fault kind adds the table by kind after the table by file.
        whole.runs[0].faults.push("frame_loss".into());
        let page = whole.html();
        assert!(page.contains("<h1>Campaign p: FAIL (1 runs)</h1>"), "{page}");
        assert!(page.contains("<td>a.toml</td><td>shifted</td><td>3</td><td>1</td>"), "{page}");
        assert!(page.contains("<p class=\"fail\">FAIL #1 s1 (shifted)"), "{page}");
        // One HTML table per Markdown table, each headed by its own header row.
        let tables = whole.table().lines().filter(|line| line.starts_with("|-") || line.starts_with("| -")).count();
        assert!(tables >= 2, "{}", whole.table());
        assert_eq!(page.matches("<table>").count(), tables, "{page}");
        assert_eq!(page.matches("<table><tr><th>").count(), tables, "{page}");
    }

    #[test]
    fn merging_rejects_duplicates_and_gaps() {
        let a = (PathBuf::from("a.json"), summary("1/2".parse().unwrap(), &[0, 2]));
        let b = (PathBuf::from("b.json"), summary("2/2".parse().unwrap(), &[1]));
        let merged = CampaignSummary::merge(&[b.clone(), a.clone()]).unwrap();
        assert_eq!(merged, summary(Partition::WHOLE, &[0, 1, 2]));
        assert!(matches!(
            CampaignSummary::merge(&[a.clone(), a.clone()]),
            Err(CampaignError::Duplicate { index: 0, .. })
        ));
        assert!(matches!(CampaignSummary::merge(&[a]), Err(CampaignError::Missing { .. })));
    }
}
