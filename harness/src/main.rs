//! `harness`: run scenarios in lockstep and say pass or fail.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use cmor_controller::LawKind;
use cmor_harness::lockstep::{self, LockstepOptions, RunOutcome};
use cmor_harness::report;
use cmor_harness::scenario::{self, ScenarioVariant};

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
        /// Override the scenario's law: paper, paper-fixed-slip, shifted, pid.
        #[arg(long, value_parser = parse_law)]
        law: Option<LawKind>,
        /// Folder for the JSON results.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
    },
    /// Run one scenario with several laws and print them side by side.
    Compare {
        file: PathBuf,
        /// Comma-separated laws.
        #[arg(long, value_delimiter = ',', value_parser = parse_law, default_value = "paper,paper-fixed-slip,shifted,pid")]
        controllers: Vec<LawKind>,
        #[arg(long, default_value = "runs")]
        out: PathBuf,
    },
}

fn parse_law(name: &str) -> Result<LawKind, String> {
    LawKind::from_name(name).ok_or_else(|| {
        let known: Vec<&str> = LawKind::ALL.iter().map(|law| law.name()).collect();
        format!("unknown law `{name}`; known laws: {}", known.join(", "))
    })
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    match run(Cli::parse()) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::from(2)
        }
    }
}

/// `Ok(all passed)`; `Err` for bad input or a failure to write results.
fn run(cli: Cli) -> anyhow::Result<bool> {
    match cli.command {
        Commands::Run { files, law, out } => {
            let mut variants = Vec::new();
            for file in &files {
                variants.extend(scenario::load(file)?);
            }
            let mut failed = 0;
            for variant in &variants {
                let variant = match law {
                    Some(law) => ScenarioVariant { scenario: variant.scenario.with_law(law), ..variant.clone() },
                    None => variant.clone(),
                };
                let outcome = lockstep::run(&variant, LockstepOptions::default())?;
                emit(&report::run_table(&outcome))?;
                write_json(&out, &outcome)?;
                failed += usize::from(!outcome.passed);
            }
            emit(&format!("scenarios: {} passed, {} failed\n", variants.len() - failed, failed))?;
            Ok(failed == 0)
        }
        Commands::Compare { file, controllers, out } => {
            if controllers.is_empty() {
                bail!("--controllers lists no law");
            }
            let mut all_passed = true;
            for variant in scenario::load(&file)? {
                let mut outcomes = Vec::new();
                for law in &controllers {
                    let with_law = ScenarioVariant { scenario: variant.scenario.with_law(*law), ..variant.clone() };
                    let outcome = lockstep::run(&with_law, LockstepOptions::default())?;
                    write_json(&out, &outcome)?;
                    all_passed &= outcome.passed;
                    outcomes.push(outcome);
                }
                emit(&format!("{}\n", report::compare_table(&variant.name, &outcomes)))?;
            }
            Ok(all_passed)
        }
    }
}

/// Print to stdout; a reader that went away (`harness … | head`) ends the program quietly.
fn emit(text: &str) -> anyhow::Result<()> {
    use std::io::Write as _;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(error) if error.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        other => other.context("writing to stdout"),
    }
}

fn result_path(out: &Path, scenario: &str, law: &str) -> PathBuf {
    let safe: String =
        scenario.chars().map(|c| if c.is_ascii_alphanumeric() || "-_.=".contains(c) { c } else { '_' }).collect();
    out.join(format!("{safe}.{law}.json"))
}

fn write_json(out: &Path, outcome: &RunOutcome) -> anyhow::Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = result_path(out, &outcome.scenario, &outcome.law);
    let json = serde_json::to_string_pretty(outcome).context("serialising results")?;
    std::fs::write(&path, json + "\n").with_context(|| format!("writing {}", path.display()))
}
