//! `harness`: run scenarios (in lockstep, in real time, or as the two programs over SocketCAN),
//! campaigns of them, the paper's table 6, reports and replays; say pass or fail.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use cmor_controller::LawKind;

use cmor_harness::lockstep;
use cmor_harness::process_run::{self, Buses};
use cmor_harness::recording::{self, RecordingOptions, RunRecorder};
use cmor_harness::run::{RunOptions, RunOutcome};
use cmor_harness::terminal::{progress_bar, suspended};
use cmor_harness::{campaign, paper_table, realtime_run, replay, report, report_html};
use cmor_scenario::{self as scenario, ScenarioVariant};

/// Exit status of a run ended by a signal, as a shell reports SIGINT.
const EXIT_INTERRUPTED: u8 = 130;
/// Exit status of a replay whose recording is cut short or damaged (and matched as far as it went).
const EXIT_INCOMPLETE: u8 = 3;

#[derive(Debug, Parser)]
#[command(name = "harness", version, about = "Hardware-in-the-loop harness for the CMo-R climbing robot")]
struct Cli {
    #[command(subcommand)]
    command: Commands,
}

#[derive(Debug, Subcommand)]
enum Commands {
    /// Run scenario files (each sweep variant in turn) and check their assertions.
    Run {
        /// Scenario files (TOML).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Override the scenario's law: paper, paper-fixed-slip, shifted, pid, compensated.
        #[arg(long, value_parser = parse_law)]
        law: Option<LawKind>,
        /// Folder for the runs' folders (result.json, recording.mcap, candump logs, report.html).
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        /// Write only result.json: no MCAP or report.
        #[arg(long)]
        no_record: bool,
        /// Also write each bus as a candump log while recording (robot.candump.log,
        /// test.candump.log); `harness export RUN candump` writes them from the MCAP later.
        #[arg(long, conflicts_with = "no_record")]
        candump: bool,
        /// How the MCAP's chunks are compressed: lz4 (the faster to write) or zstd (the
        /// smaller file, about a fifth).
        #[arg(long, value_enum, default_value = "lz4", conflicts_with = "no_record")]
        compression: Compression,
        /// Run in real time (wall-clock duration): the two cores on threads of their own at
        /// absolute deadlines, over in-process buses, instead of lockstep.
        #[arg(long, conflicts_with = "bus")]
        realtime: bool,
        /// With --realtime: a socketcand endpoint on the in-process robot bus at this address
        /// (e.g. 127.0.0.1:29536), so that CAN tools (python-can's `socketcand` interface,
        /// SavvyCAN) watch the run and put frames on its bus, on machines without SocketCAN.
        #[arg(long, requires = "realtime")]
        socketcand: Option<std::net::SocketAddr>,
        /// Run over this SocketCAN robot bus with the `controller` and `drive-emulator`
        /// programs as child processes, in real time (e.g. vcan0; see vcan-setup/).
        #[arg(long)]
        bus: Option<String>,
        /// The test bus for --bus.
        #[arg(long, default_value = "vcan1", requires = "bus")]
        test_bus: String,
        /// For scenarios with robot-bus faults: the drive emulator's bus, joined to --bus by the
        /// `fault-gateway` program that applies them (e.g. vcan2).
        #[arg(long, requires = "bus")]
        emulator_bus: Option<String>,
        /// Run an EtherCAT scenario with `controller --ethercat` and `drive-emulator
        /// --ethercat` as child processes at the two ends of a veth pair, in a network
        /// namespace the harness creates and deletes (needs root, or CAP_SYS_ADMIN,
        /// CAP_NET_ADMIN and CAP_NET_RAW).
        #[arg(long, conflicts_with_all = ["bus", "realtime"])]
        ethercat: bool,
        /// Also write the results as a JUnit XML report here (one test case per variant and
        /// law, each assertion's verdict in it), for CI dashboards.
        #[arg(long)]
        junit: Option<PathBuf>,
        /// Serve the runs live over the Foxglove WebSocket protocol at this address
        /// (127.0.0.1:8765 when given bare; port 0 picks a free one): every channel the
        /// recording has, as it is recorded, and a 3-D scene (/scene, /tf). Open it in
        /// Foxglove with docs/foxglove-layout.json.
        #[arg(long, num_args = 0..=1, default_missing_value = "127.0.0.1:8765", conflicts_with = "no_record")]
        live: Option<std::net::SocketAddr>,
        /// With --live: start the first run once a viewer has subscribed.
        #[arg(long, requires = "live")]
        wait_for_viewer: bool,
        /// Hold a lockstep run to this many run seconds per wall-clock second (1.0: real
        /// time), to watch it live; as fast as it runs by default.
        #[arg(long, conflicts_with_all = ["realtime", "bus", "ethercat"], value_parser = parse_pace)]
        pace: Option<f64>,
    },
    /// Run one scenario with several laws and print them side by side.
    Compare {
        file: PathBuf,
        /// Comma-separated laws.
        #[arg(long, value_delimiter = ',', value_parser = parse_law, default_value = "paper,paper-fixed-slip,shifted,pid,compensated")]
        controllers: Vec<LawKind>,
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        #[arg(long)]
        no_record: bool,
    },
    /// Run linear-tracking scenarios on a physical plant with several laws and print the
    /// paper's table 6 (RMSE x and y per plane, without and with slip estimation) beside the
    /// paper's own numbers; writes table6.md and table6.json into --out.
    Table6 {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[arg(long, value_delimiter = ',', value_parser = parse_law, default_value = "paper-fixed-slip,paper,shifted,pid,compensated")]
        controllers: Vec<LawKind>,
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        /// Record every run (MCAP, candump logs, report); off by default, as a table is many runs.
        #[arg(long)]
        record: bool,
        /// Runs at once; the machine's cores by default.
        #[arg(long)]
        jobs: Option<usize>,
    },
    /// Run a campaign: every scenario file given and under the folders given, each variant with
    /// each law, on all cores; prints a summary, writes campaign.json, exits 1 on any failure.
    /// `harness campaign merge SHARE.json…` joins the shares of a partitioned campaign.
    #[command(args_conflicts_with_subcommands = true)]
    Campaign {
        #[command(subcommand)]
        merge: Option<CampaignCommand>,
        /// Scenario files and folders.
        inputs: Vec<PathBuf>,
        /// Laws to run each variant with; each scenario's own when absent.
        #[arg(long, value_delimiter = ',', value_parser = parse_law)]
        controllers: Vec<LawKind>,
        /// Run only the K-th of N shares (every N-th run from the K-th), e.g. for a CI matrix.
        #[arg(long, default_value = "1/1")]
        partition: campaign::Partition,
        #[arg(long)]
        jobs: Option<usize>,
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        /// Record every run (MCAP, candump logs, report).
        #[arg(long)]
        record: bool,
        /// Also write the results as a JUnit XML report here (one test case per run).
        #[arg(long)]
        junit: Option<PathBuf>,
    },
    /// Write report.html for a recorded run folder (done after every `run`).
    Report {
        /// A run's folder (or its recording.mcap).
        run: PathBuf,
    },
    /// Write a recorded run in the format another tool wants, from its MCAP: candump logs
    /// (can-utils, cantools), a pcapng capture (Wireshark: both CAN buses and the EtherCAT
    /// link) or the per-cycle signals as CSV.
    Export {
        /// A run's folder (or its recording.mcap).
        run: PathBuf,
        /// candump, pcapng or csv.
        #[arg(value_enum)]
        format: cmor_harness::export::ExportFormat,
        /// Folder for the files; the run's folder by default.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Feed a recorded run's robot bus into a fresh controller core and report where its
    /// outputs diverge from the recording.
    Replay {
        /// A run's folder (or its recording.mcap).
        run: PathBuf,
        /// Replay with another law than the recorded one.
        #[arg(long, value_parser = parse_law)]
        law: Option<LawKind>,
    },
}

#[derive(Debug, Subcommand)]
enum CampaignCommand {
    /// Join the campaign.json of each share into the summary of the whole campaign.
    Merge {
        #[arg(required = true)]
        shares: Vec<PathBuf>,
        /// Where the merged campaign.json goes.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
    },
}

fn parse_pace(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(pace) if pace.is_finite() && pace > 0.0 => Ok(pace),
        _ => Err(format!(
            "`{text}` is not a pace: give run seconds per wall-clock second, a number > 0 (1.0 is real time)"
        )),
    }
}

fn parse_law(name: &str) -> Result<LawKind, String> {
    name.parse().map_err(|_| {
        let known: Vec<&str> = LawKind::ALL.iter().map(|law| law.name()).collect();
        format!("unknown law `{name}`; known laws: {}", known.join(", "))
    })
}

fn main() -> ExitCode {
    {
        use tracing_subscriber::layer::SubscriberExt as _;
        use tracing_subscriber::util::SubscriberInitExt as _;
        let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into());
        // Through the progress area: a warning between two redraws of a bar is printed whole.
        let stderr = tracing_subscriber::fmt::layer().with_writer(cmor_harness::terminal::log_writer);
        // The recording gets INFO and above whatever RUST_LOG says for stderr.
        tracing_subscriber::registry()
            .with(cmor_harness::log_capture::LogCapture)
            .with(tracing_subscriber::Layer::with_filter(stderr, filter))
            .init();
    }
    let cli = Cli::parse();
    if let Err(error) = cmor_harness::interrupt::install() {
        tracing::warn!("no SIGINT/SIGTERM handler ({error}): a signal will end runs without finishing their files");
    }
    match run(cli) {
        Ok(_) if cmor_harness::interrupt::requested() => ExitCode::from(EXIT_INTERRUPTED),
        Ok(Verdict::Passed) => ExitCode::SUCCESS,
        Ok(Verdict::Failed) => ExitCode::from(1),
        Ok(Verdict::Incomplete) => ExitCode::from(EXIT_INCOMPLETE),
        Err(error) if cmor_harness::interrupt::requested() => {
            eprintln!("interrupted: {}", error_chain(&error));
            ExitCode::from(EXIT_INTERRUPTED)
        }
        Err(error) => {
            eprintln!("error: {}", error_chain(&error));
            ExitCode::from(2)
        }
    }
}

/// How a command ended, when it ran to its end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Verdict {
    Passed,
    /// An assertion failed, or a replay diverged.
    Failed,
    /// A replay of a cut-short or damaged recording that matched as far as it went.
    Incomplete,
}

impl From<bool> for Verdict {
    fn from(passed: bool) -> Self {
        if passed { Self::Passed } else { Self::Failed }
    }
}

/// An error and its causes, each said once (a message that already quotes its cause is not
/// followed by it again).
fn error_chain(error: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in error.chain() {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&cause);
        }
    }
    text
}

/// How it ended; `Err` for bad input or a failure to write results.
fn run(cli: Cli) -> anyhow::Result<Verdict> {
    match cli.command {
        Commands::Run {
            files,
            law,
            out,
            no_record,
            candump,
            compression,
            realtime,
            socketcand,
            bus,
            test_bus,
            emulator_bus,
            ethercat,
            junit,
            live,
            wait_for_viewer,
            pace,
        } => {
            let mode = match (realtime, bus, ethercat) {
                (_, _, true) => Mode::ProgramsOverEthercat,
                (_, Some(robot), false) => Mode::Programs(Buses { robot, test: test_bus, emulator_side: emulator_bus }),
                (true, None, false) => Mode::RealTime(socketcand),
                (false, None, false) => Mode::Lockstep,
            };
            let mut variants = Vec::new();
            for file in &files {
                variants.extend(scenario::load_until(file, &cmor_harness::interrupt::STOP)?);
            }
            let mut names = std::collections::BTreeMap::new();
            for variant in &variants {
                if let Some(first) = names.insert(variant.name.clone(), variant.source.clone()) {
                    bail!(
                        "{} and {} both name a run `{}`: their results would overwrite one folder",
                        first.display(),
                        variant.source.display(),
                        variant.name
                    );
                }
            }
            let live = match live {
                Some(address) => {
                    let options = cmor_harness::live::LiveOptions { address, name: "cmor-hil harness".into() };
                    let view = cmor_harness::live::LiveView::start(&options)?;
                    eprintln!(
                        "live: ws://{} (Foxglove: Open connection → Foxglove WebSocket; layout docs/foxglove-layout.json)",
                        view.address()
                    );
                    if wait_for_viewer {
                        eprintln!("live: waiting for a viewer to subscribe (Ctrl-C ends)");
                        view.wait_for_viewer(&cmor_harness::interrupt::STOP);
                    }
                    Some(std::sync::Arc::new(view))
                }
                None => None,
            };
            let watch = Watch { live, pace, compression: compression.into() };
            let progress = progress_bar(variants.len());
            let mut failed = 0;
            let mut done = 0;
            let mut cases = Vec::new();
            for variant in &variants {
                if cmor_harness::interrupt::requested() {
                    break;
                }
                let variant = match law {
                    Some(law) => ScenarioVariant { scenario: variant.scenario.with_law(law), ..variant.clone() },
                    None => variant.clone(),
                };
                progress.set_message(variant.name.clone());
                let started = std::time::Instant::now();
                let record = if no_record {
                    Record::Nothing
                } else if candump {
                    Record::WithCandump
                } else {
                    Record::Mcap
                };
                let (outcome, notes) = run_variant(&variant, &out, record, &mode, &watch)?;
                cases.push(cmor_harness::junit::TestCase::of(&outcome, started.elapsed().as_secs_f64()));
                suspended(|| emit(&format!("{}{notes}", report::run_table(&outcome))))?;
                progress.inc(1);
                failed += usize::from(!outcome.passed);
                done += 1;
            }
            progress.finish_and_clear();
            if let Some(path) = &junit {
                cmor_harness::junit::write(path, "harness run", &cases)?;
            }
            let skipped = variants.len() - done;
            let skipped = if skipped > 0 { format!(", {skipped} not run (interrupted)") } else { String::new() };
            emit(&format!("scenarios: {} passed, {} failed{skipped}\n", done - failed, failed))?;
            Ok((failed == 0).into())
        }
        Commands::Compare { file, controllers, out, no_record } => {
            if controllers.is_empty() {
                bail!("--controllers lists no law");
            }
            let variants = scenario::load_until(&file, &cmor_harness::interrupt::STOP)?;
            let progress = progress_bar(variants.len() * controllers.len());
            let mut all_passed = true;
            for variant in variants {
                let mut outcomes = Vec::new();
                let mut run_dirs = Vec::new();
                for law in &controllers {
                    if cmor_harness::interrupt::requested() {
                        break;
                    }
                    let with_law = ScenarioVariant { scenario: variant.scenario.with_law(*law), ..variant.clone() };
                    progress.set_message(format!("{} / {}", variant.name, law.name()));
                    let (outcome, _) =
                        run_variant(&with_law, &out, Record::when(!no_record), &Mode::Lockstep, &Watch::default())?;
                    progress.inc(1);
                    all_passed &= outcome.passed;
                    run_dirs.push(run_dir(&out, &outcome.scenario, &outcome.law));
                    outcomes.push(outcome);
                }
                let mut notes = String::new();
                if !no_record && !outcomes.is_empty() {
                    let page = out.join(format!("{}.compare.html", safe_name(&variant.name)));
                    report_html::write_comparison(&run_dirs, &page)?;
                    notes = format!("comparison report: {}\n", page.display());
                }
                suspended(|| emit(&format!("{}\n{notes}", report::compare_table(&variant.name, &outcomes))))?;
            }
            progress.finish_and_clear();
            Ok(all_passed.into())
        }
        Commands::Table6 { files, controllers, out, record, jobs } => {
            if controllers.is_empty() {
                bail!("--controllers lists no law");
            }
            let mut runs = Vec::new();
            for file in &files {
                for variant in scenario::load_until(file, &cmor_harness::interrupt::STOP)? {
                    let Some(tilt_deg) = variant.scenario.plant.tilt_deg() else {
                        bail!(
                            "{}: {} runs on a kinematic plant; table 6 compares planes of a physical plant \
                             ([plant] model = \"physical\")",
                            file.display(),
                            variant.name
                        );
                    };
                    for law in &controllers {
                        let with_law = ScenarioVariant { scenario: variant.scenario.with_law(*law), ..variant.clone() };
                        runs.push((tilt_deg, with_law));
                    }
                }
            }
            let variants: Vec<ScenarioVariant> = runs.iter().map(|(_, v)| v.clone()).collect();
            let table_runs = run_in_parallel(&variants, default_jobs(jobs), &out, record, |i, outcome| {
                paper_table::TableRun::new(runs[i].0, outcome)
            })?;
            let table = paper_table::Table6::from_runs(&table_runs);
            let text = table.markdown();
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let md = out.join("table6.md");
            cmor_harness::files::write_whole(&md, &text).with_context(|| format!("writing {}", md.display()))?;
            let json = out.join("table6.json");
            let body = serde_json::json!({ "table": table, "runs": table_runs });
            cmor_harness::files::write_whole(&json, serde_json::to_string_pretty(&body)?)
                .with_context(|| format!("writing {}", json.display()))?;
            let failed = table_runs.iter().filter(|r| !r.passed).count();
            emit(&format!(
                "{text}
runs: {} passed, {failed} failed; table: {}, {}\n",
                table_runs.len() - failed,
                md.display(),
                json.display()
            ))?;
            Ok((failed == 0).into())
        }
        Commands::Campaign { merge: Some(CampaignCommand::Merge { shares, out }), .. } => {
            let mut read = Vec::new();
            for share in shares {
                let summary = campaign::CampaignSummary::read(&share)?;
                read.push((share, summary));
            }
            let merged = campaign::CampaignSummary::merge(&read)?;
            finish_campaign(&merged, &out)
        }
        Commands::Campaign { merge: None, inputs, controllers, partition, jobs, out, record, junit } => {
            if inputs.is_empty() {
                bail!("campaign: give scenario files or folders (or `merge SHARE.json…`)");
            }
            let plan = campaign::plan(&campaign::scenario_files(&inputs)?, &controllers)?;
            let plan_id = campaign::plan_id(&plan);
            let share: Vec<&campaign::PlannedRun> = plan.iter().filter(|r| partition.includes(r.index)).collect();
            let variants: Vec<ScenarioVariant> = share.iter().map(|r| r.variant.clone()).collect();
            let runs = run_in_parallel(&variants, default_jobs(jobs), &out, record, |i, outcome| {
                campaign::RunSummary::new(share[i].index, &share[i].variant, outcome)
            })?;
            let summary = campaign::CampaignSummary { plan_id, total_runs: plan.len(), partition, runs };
            if let Some(path) = &junit {
                let cases: Vec<_> = summary.runs.iter().map(campaign::RunSummary::test_case).collect();
                cmor_harness::junit::write(path, &format!("harness campaign {}", summary.plan_id), &cases)?;
            }
            finish_campaign(&summary, &out)
        }
        Commands::Report { run } => {
            let dir = run_folder(&run)?;
            let page = report_html::write_report(&dir)?;
            emit(&format!("{}\n", page.display()))?;
            Ok(Verdict::Passed)
        }
        Commands::Export { run, format, out } => {
            let dir = run_folder(&run)?;
            let mcap = dir.join(recording::MCAP_FILE);
            let exported = cmor_harness::export::export(&mcap, format, out.as_deref().unwrap_or(&dir))?;
            let mut text = String::new();
            for (path, count) in &exported.files {
                let what = if format == cmor_harness::export::ExportFormat::Csv { "rows" } else { "frames" };
                text += &format!("{}: {count} {what}\n", path.display());
            }
            if exported.files.is_empty() {
                text += "no CAN frames in the recording: nothing to write\n";
            }
            if let Some(cut) = &exported.incomplete {
                text += &format!("the recording is not whole ({cut}): exported as far as it is\n");
            }
            emit(&text)?;
            Ok(if exported.incomplete.is_some() { Verdict::Incomplete } else { Verdict::Passed })
        }
        Commands::Replay { run, law } => {
            let dir = run_folder(&run)?;
            let result = replay::replay(&dir.join(recording::MCAP_FILE), law)?;
            emit(&result.to_string())?;
            Ok(match result.verdict() {
                replay::ReplayVerdict::Identical => Verdict::Passed,
                replay::ReplayVerdict::Diverged { .. } => Verdict::Failed,
                replay::ReplayVerdict::Incomplete { .. } => Verdict::Incomplete,
            })
        }
    }
}

/// Run variants on `jobs` threads, keeping `keep(i, outcome)` of each; results in the input's order.
fn run_in_parallel<T: Send>(
    runs: &[ScenarioVariant],
    jobs: usize,
    out: &Path,
    record: bool,
    keep: impl Fn(usize, &RunOutcome) -> T + Sync,
) -> anyhow::Result<Vec<T>> {
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs.max(1)).build().context("starting the job threads")?;
    let progress = progress_bar(runs.len());
    // In the order of `runs`; a run not started because of a signal is left out.
    let kept: anyhow::Result<Vec<Option<T>>> = pool.install(|| {
        runs.par_iter()
            .enumerate()
            .map(|(i, variant)| {
                if cmor_harness::interrupt::requested() {
                    return Ok(None);
                }
                progress.set_message(format!("{} / {}", variant.name, variant.scenario.controller.law.name()));
                // A panicking run is this run's error, not the campaign's end.
                let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    run_variant(variant, out, Record::when(record), &Mode::Lockstep, &Watch::default())
                }));
                let (outcome, _) =
                    ran.unwrap_or_else(|_| Err(anyhow::anyhow!("{}: the run panicked", variant.name)))?;
                progress.inc(1);
                Ok(Some(keep(i, &outcome)))
            })
            .collect()
    });
    progress.finish_and_clear();
    Ok(kept?.into_iter().flatten().collect())
}

/// Print a campaign's table and write its campaign.json; `Ok(no failures)`.
fn finish_campaign(summary: &campaign::CampaignSummary, out: &Path) -> anyhow::Result<Verdict> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = out.join("campaign.json");
    cmor_harness::files::write_whole(&path, serde_json::to_string_pretty(summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    let table = out.join("campaign.md");
    cmor_harness::files::write_whole(&table, summary.table())
        .with_context(|| format!("writing {}", table.display()))?;
    let page = out.join("campaign.html");
    cmor_harness::files::write_whole(&page, summary.html()).with_context(|| format!("writing {}", page.display()))?;
    let failed = summary.failed();
    let p = summary.partition;
    emit(&format!(
        "{}\ncampaign {}: share {}/{}, {} of {} runs: {} passed, {failed} failed; summary: {}, {}\n",
        summary.table(),
        summary.plan_id,
        p.index,
        p.count,
        summary.runs.len(),
        summary.total_runs,
        summary.runs.len() - failed,
        path.display(),
        page.display()
    ))?;
    Ok((failed == 0).into())
}

fn default_jobs(jobs: Option<usize>) -> usize {
    jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from)).max(1)
}

/// A run's folder from the folder itself or a file in it.
/// A run's folder, given as itself or as its `recording.mcap`.
fn run_folder(path: &Path) -> anyhow::Result<PathBuf> {
    if !path.is_file() {
        return Ok(path.to_path_buf());
    }
    if path.file_name().is_some_and(|name| name == recording::MCAP_FILE) {
        return Ok(path.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf));
    }
    bail!(
        "{} is a file, not a run's folder: give the folder a run left (runs/<scenario>.<law>/) or its {}",
        path.display(),
        recording::MCAP_FILE
    )
}

/// How a run's frames are carried and its clock kept.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Mode {
    Lockstep,
    /// In process, in real time; with a socketcand endpoint on the robot bus where asked.
    RealTime(Option<std::net::SocketAddr>),
    /// The two programs over SocketCAN.
    Programs(Buses),
    /// The two programs over EtherCAT, on veth in a network namespace.
    ProgramsOverEthercat,
}

/// What a run leaves beside its result.json.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Record {
    Nothing,
    /// The MCAP recording and the report.
    Mcap,
    /// And a candump log per bus.
    WithCandump,
}

impl Record {
    fn when(record: bool) -> Self {
        if record { Self::Mcap } else { Self::Nothing }
    }
}

/// Who watches a run as it happens, how fast a lockstep run goes for them, and how what they
/// watch is kept.
#[derive(Debug, Default)]
struct Watch {
    live: Option<std::sync::Arc<cmor_harness::live::LiveView>>,
    pace: Option<f64>,
    compression: cmor_recorder::ChunkCompression,
}

/// `--compression`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Compression {
    Lz4,
    Zstd,
}

impl From<Compression> for cmor_recorder::ChunkCompression {
    fn from(compression: Compression) -> Self {
        match compression {
            Compression::Lz4 => Self::Lz4,
            Compression::Zstd => Self::Zstd,
        }
    }
}

/// Run one variant into its folder: result.json always; the recording and the report unless
/// `record` is `Nothing`. Returns the outcome and lines saying where the files are.
fn run_variant(
    variant: &ScenarioVariant,
    out: &Path,
    record: Record,
    mode: &Mode,
    watch: &Watch,
) -> anyhow::Result<(RunOutcome, String)> {
    let dir = run_dir(out, &variant.name, variant.scenario.controller.law.name());
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let options = RunOptions { stop: Some(&cmor_harness::interrupt::STOP), ..RunOptions::default() };
    let mut recorder = if record != Record::Nothing {
        let mode_name = match mode {
            Mode::Lockstep => "lockstep",
            Mode::RealTime(_) => "realtime",
            Mode::Programs(_) => "programs over SocketCAN",
            Mode::ProgramsOverEthercat => "programs over EtherCAT (veth)",
        };
        let mut options = match mode {
            Mode::Lockstep => RecordingOptions::default(),
            Mode::RealTime(_) | Mode::Programs(_) | Mode::ProgramsOverEthercat => RecordingOptions::real_time(),
        };
        options.network = variant.scenario.controller_config().robot_network()?;
        options.candump = record == Record::WithCandump;
        options.compression = watch.compression;
        options.plane_tilt_rad = variant.scenario.plant.tilt_deg().unwrap_or(0.0).to_radians();
        if let Some(live) = &watch.live {
            options.live = Some(std::sync::Arc::clone(live));
        }
        if *mode == Mode::Lockstep {
            options.pace = watch.pace;
        }
        Some(RunRecorder::start(&dir, recording::run_metadata(variant, mode_name), &options)?)
    } else {
        None
    };
    let outcome: anyhow::Result<RunOutcome> = match mode {
        Mode::Lockstep => lockstep::run_recorded(variant, options, recorder.as_mut()).map_err(Into::into),
        Mode::RealTime(socketcand) => {
            realtime_run::run_realtime_with(variant, options, recorder.as_mut(), *socketcand).map_err(Into::into)
        }
        Mode::Programs(buses) => process_run::run_on_buses(variant, options, buses, &dir, recorder.as_mut())
            .with_context(|| format!("{} over {}", variant.name, buses.robot)),
        Mode::ProgramsOverEthercat => {
            cmor_harness::ethercat_process_run::run_over_veth(variant, options, &dir, recorder.as_mut())
                .with_context(|| format!("{} over EtherCAT on veth", variant.name))
        }
    };
    // The recording is finished whatever the outcome: it is valid up to the failure.
    let summary = recorder.map(RunRecorder::finish).transpose();
    let outcome = outcome?;
    let summary = summary?;
    write_json(&dir.join("result.json"), &outcome)?;
    let mut notes = format!("results: {}\n", dir.display());
    let dcfs = cmor_harness::dcf_record::write_dcfs(&dir, variant, &outcome.configured)?;
    if dcfs > 0 {
        notes +=
            &format!("configured: {dcfs} DCF files in {}\n", dir.join(cmor_harness::dcf_record::DCF_DIR).display());
    }
    if let Some(timing) = &outcome.timing {
        notes += &report::timing_lines(timing);
    }
    if let Some(summary) = summary {
        let page = report_html::write_report(&dir)?;
        notes += &format!(
            "recorded: {} messages, {:.1} MB; report: {}\n",
            summary.messages,
            summary.bytes as f64 / 1e6,
            page.display()
        );
    }
    Ok((outcome, notes))
}

/// Print to stdout; a reader that went away (`harness … | head`) ends the program quietly.
fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(error) if error.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        other => other.context("writing to stdout"),
    }
}

fn safe_name(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.=".contains(c) { c } else { '_' }).collect()
}

fn run_dir(out: &Path, scenario: &str, law: &str) -> PathBuf {
    out.join(format!("{}.{law}", safe_name(scenario)))
}

fn write_json(path: &Path, outcome: &RunOutcome) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(outcome).context("serialising results")?;
    cmor_harness::files::write_whole(path, json + "\n").with_context(|| format!("writing {}", path.display()))
}
