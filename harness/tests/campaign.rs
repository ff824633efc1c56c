//! `harness campaign`: a campaign split into shares and merged gives the summary of the
//! unsplit run, byte for byte; failures set the exit status; bad shares are refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

fn harness(args: &[&str]) -> Output {
    Command::new(HARNESS).args(args).output().expect("harness runs")
}

/// A folder of two scenario files (one nested), five variants in all.
fn campaign_dir(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("campaign-tests").join(test);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("scenarios/wall")).unwrap();
    let line = |name: &str, plant: &str, sweep: &str| {
        format!(
            "name = \"{name}\"\nduration_s = 1.5\ncontrol_period_s = 0.005\n{plant}\n[trajectory]\nkind = \"line\"\n\
             heading_deg = 30.0\nspeed_m_s = 0.5\nlength_m = 2.0\n[sweep]\n{sweep}\n"
        )
    };
    std::fs::write(dir.join("scenarios/floor.toml"), line("floor", "", "seed = [1, 2]")).unwrap();
    std::fs::write(
        dir.join("scenarios/wall/wall.toml"),
        line("wall", "[plant]\nmodel = \"physical\"\ntilt_deg = 90.0\n", "\"plant.tilt_deg\" = [50.0, 60.0, 90.0]"),
    )
    .unwrap();
    dir
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// One share of the campaign of `scenarios` under two laws, into `out`; its summary.
fn share(scenarios: &Path, partition: &str, out: &Path) -> PathBuf {
    let output = harness(&[
        "campaign",
        path(scenarios),
        "--controllers",
        "shifted,pid",
        "--partition",
        partition,
        "--out",
        path(out),
    ]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    out.join("campaign.json")
}

#[test]
fn a_campaign_split_in_three_and_merged_equals_the_unsplit_run() {
    let dir = campaign_dir("split");
    let scenarios = dir.join("scenarios");
    let whole = dir.join("whole");
    let output = harness(&["campaign", path(&scenarios), "--controllers", "shifted,pid", "--out", path(&whole)]);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("10 of 10 runs: 10 passed, 0 failed"), "{stdout}");
    let mut shares = Vec::new();
    for k in 1..=3 {
        shares.push(share(&scenarios, &format!("{k}/3"), &dir.join(format!("share{k}"))));
    }
    let merged = dir.join("merged");
    let mut args = vec!["campaign", "merge"];
    // Shares in any order.
    args.extend(shares.iter().rev().map(|s| path(s)));
    args.extend(["--out", path(&merged)]);
    let output = harness(&args);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let whole_json = std::fs::read(whole.join("campaign.json")).unwrap();
    assert_eq!(std::fs::read(merged.join("campaign.json")).unwrap(), whole_json);
    // A share given twice is refused, naming both files.
    let output = harness(&["campaign", "merge", path(&shares[0]), path(&shares[0]), "--out", path(&merged)]);
    assert_eq!(output.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&output.stderr).contains("again in"),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    // A share of another split (1/2 with the 1/3 shares) is named as such.
    let half = share(&scenarios, "1/2", &dir.join("half"));
    let output = harness(&["campaign", "merge", path(&half), path(&shares[1]), "--out", path(&merged)]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("is share 2/3 of the campaign") && stderr.contains("is share 1/2"), "{stderr}");
}

#[test]
fn a_failing_run_fails_the_campaign_and_is_listed() {
    let dir = campaign_dir("failing");
    let file = dir.join("scenarios/floor.toml");
    let text = std::fs::read_to_string(&file).unwrap() + "[assert]\nmax_rmse_y_m = 0.0\n";
    std::fs::write(&file, text).unwrap();
    let output = harness(&["campaign", path(&file), "--out", path(&dir.join("runs"))]);
    assert_eq!(output.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(stdout.contains("FAIL #0 floor[seed=1]") && stdout.contains("max_rmse_y_m"), "{stdout}");
}

#[test]
fn a_bad_partition_is_a_clear_cli_error() {
    let output = harness(&["campaign", "scenarios", "--partition", "4/3"]);
    assert_eq!(output.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&output.stderr).contains("K must be in 1..=N"));
}

/// `--junit` of `campaign` and of `run`, read by a real JUnit consumer (python's
/// `junitparser`, as CI dashboards' importers read it): one case per run, the failing one with
/// its assertion in the failure's message, every case's verdicts in its output.
#[test]
fn junit_reports_of_a_campaign_and_a_run_are_read_by_a_junit_parser() {
    let have = Command::new("python3").args(["-c", "import junitparser"]).output().is_ok_and(|o| o.status.success());
    if !have {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "python3 with junitparser is required but missing");
        eprintln!("skipped: python3 -m pip install junitparser (.ci/run installs it)");
        return;
    }
    let dir = campaign_dir("junit");
    let file = dir.join("scenarios/floor.toml");
    // Its twin that cannot pass: two runs each.
    let bad = dir.join("scenarios/bad.toml");
    let text = std::fs::read_to_string(&file).unwrap().replace("name = \"floor\"", "name = \"bad\"");
    std::fs::write(&bad, text + "[assert]\nmax_rmse_y_m = 0.0\n").unwrap();
    let campaign_xml = dir.join("campaign.xml");
    let output = harness(&[
        "campaign",
        path(&file),
        path(&bad),
        "--out",
        path(&dir.join("runs")),
        "--junit",
        path(&campaign_xml),
    ]);
    assert_eq!(output.status.code(), Some(1), "{}", String::from_utf8_lossy(&output.stderr));
    let run_xml = dir.join("run.xml");
    let output = harness(&[
        "run",
        path(&file),
        path(&bad),
        "--no-record",
        "--out",
        path(&dir.join("runs")),
        "--junit",
        path(&run_xml),
    ]);
    assert_eq!(output.status.code(), Some(1), "{}", String::from_utf8_lossy(&output.stderr));
    let script = r#"
import json, sys
from junitparser import JUnitXml, Failure
cases = []
for suite in JUnitXml.fromfile(sys.argv[1]):
    for case in suite:
        failures = [r.message for r in case.result if isinstance(r, Failure)]
        cases.append({"name": case.name, "classname": case.classname, "failures": failures,
                      "out": case.system_out or "", "time": case.time})
print(json.dumps(cases))
"#;
    for (xml, runs) in [(&campaign_xml, 4), (&run_xml, 4)] {
        let parsed = Command::new("python3").args(["-c", script, path(xml)]).output().unwrap();
        assert!(parsed.status.success(), "{}", String::from_utf8_lossy(&parsed.stderr));
        let cases: serde_json::Value = serde_json::from_slice(&parsed.stdout).unwrap();
        let cases = cases.as_array().unwrap();
        assert_eq!(cases.len(), runs, "{cases:?}");
        let failed: Vec<_> = cases.iter().filter(|c| !c["failures"].as_array().unwrap().is_empty()).collect();
        assert_eq!(failed.len(), 2, "the two runs with max_rmse_y_m = 0: {cases:?}");
        for case in &failed {
            let message = case["failures"][0].as_str().unwrap();
            assert!(message.contains("max_rmse_y_m") && message.contains("FAIL"), "{message}");
            assert!(case["name"].as_str().unwrap().starts_with("bad["), "{case}");
            assert!(case["classname"].as_str().unwrap().ends_with("bad.toml"), "{case}");
        }
        assert!(cases.iter().all(|c| c["out"].as_str().unwrap().contains("no_divergence")), "{cases:?}");
    }
}

/// The steps a CI engine runs for one of docs/campaign/'s configurations, as
/// tests/python/ci_config_commands.py reads them with PyYAML.
#[derive(Debug, serde::Deserialize)]
struct CiJobs {
    shares: Vec<CiJob>,
    merge: CiJob,
}

#[derive(Debug, serde::Deserialize)]
struct CiJob {
    env: std::collections::BTreeMap<String, String>,
    steps: Vec<String>,
}

/// Run docs/campaign/`file` (read as `engine` reads it) over the test's scenarios the way
/// the engine would: every share job's steps in a shell with the engine's variables, then the
/// merge job's; `cargo build` stands for the test's own harness binary. Returns the folder the
/// jobs ran in.
fn run_ci_configuration(engine: &str, file: &str) -> PathBuf {
    let dir = campaign_dir(&format!("ci-{engine}"));
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/campaign").join(file);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/python/ci_config_commands.py");
    let read = Command::new("python3").args([path(&script), engine, path(&config)]).output().unwrap();
    assert!(read.status.success(), "{}: {}", config.display(), String::from_utf8_lossy(&read.stderr));
    let jobs: CiJobs = serde_json::from_slice(&read.stdout).unwrap();
    assert!(jobs.shares.len() >= 2, "{jobs:?}");

    // `cargo build … --bin harness` in a job: the binary this test was built with, where cargo
    // would put it. Any other cargo command in a configuration fails the test.
    let tools = dir.join("tools");
    std::fs::create_dir_all(&tools).unwrap();
    let cargo = tools.join("cargo");
    std::fs::write(
        &cargo,
        format!(
            "#!/bin/sh\nset -e\n[ \"$*\" = \"build --release --locked -p cmor-harness --bin harness\" ] || \
             {{ echo \"unexpected: cargo $*\" >&2; exit 1; }}\nmkdir -p target/release\nln -sf '{HARNESS}' target/release/harness\n"
        ),
    )
    .unwrap();
    std::fs::set_permissions(&cargo, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    // A Kubernetes pod's image has the harness on its PATH; the CI jobs build it.
    if engine == "kubernetes" {
        std::os::unix::fs::symlink(HARNESS, tools.join("harness")).unwrap();
    }
    let system_path = std::env::var("PATH").unwrap_or_default();
    let github_path = dir.join("github-path");
    for job in jobs.shares.iter().chain([&jobs.merge]) {
        let mut job_path = format!("{}:{system_path}", tools.display());
        std::fs::write(&github_path, "").unwrap();
        for step in &job.steps {
            let shell = if engine == "kubernetes" { ["/bin/sh", "-c"] } else { ["bash", "-ec"] };
            let output = Command::new(shell[0])
                .args([shell[1], step])
                .current_dir(&dir)
                .envs(&job.env)
                .env("PATH", &job_path)
                .env("GITHUB_PATH", &github_path)
                .output()
                .unwrap();
            assert!(
                output.status.success(),
                "{file}: `{step}` with {:?}: {}",
                job.env,
                String::from_utf8_lossy(&output.stderr)
            );
            // What a step appends to $GITHUB_PATH is on the PATH of the job's later steps.
            for added in std::fs::read_to_string(&github_path).unwrap().lines() {
                job_path = format!("{added}:{job_path}");
            }
            std::fs::write(&github_path, "").unwrap();
        }
    }
    dir
}

/// The unsplit campaign of `dir`'s scenarios, each with its own law, run in `dir` as the
/// jobs ran: its campaign.json.
fn unsplit_campaign(dir: &Path) -> String {
    let output = Command::new(HARNESS)
        .args(["campaign", "scenarios", "--out", "whole"])
        .current_dir(dir)
        .output()
        .expect("harness runs");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    std::fs::read_to_string(dir.join("whole/campaign.json")).unwrap()
}

fn python_with_yaml() -> bool {
    let have = Command::new("python3").args(["-c", "import yaml"]).output().is_ok_and(|o| o.status.success());
    if !have {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "python3 with PyYAML is required but missing");
        eprintln!("skipped: python3 -m pip install pyyaml (.ci/run installs it)");
    }
    have
}

/// Run a configuration of docs/campaign/ and compare its merged summary (at `merged`, in the
/// jobs' folder) with the unsplit campaign's.
fn assert_merges_to_the_unsplit_campaign(engine: &str, file: &str, merged: &str) {
    if !python_with_yaml() {
        return;
    }
    let dir = run_ci_configuration(engine, file);
    let merged = std::fs::read_to_string(dir.join(merged)).unwrap();
    assert_eq!(merged, unsplit_campaign(&dir), "{file}");
}

#[test]
fn the_github_actions_matrix_workflow_merges_to_the_unsplit_campaign() {
    assert_merges_to_the_unsplit_campaign("github", "github-actions.yml", "campaign/campaign.json");
}

#[test]
fn the_gitlab_parallel_job_merges_to_the_unsplit_campaign() {
    assert_merges_to_the_unsplit_campaign("gitlab", "gitlab-ci.yml", "campaign/campaign.json");
}

#[test]
fn the_kubernetes_indexed_job_merges_to_the_unsplit_campaign() {
    assert_merges_to_the_unsplit_campaign(
        "kubernetes",
        "kubernetes-indexed-job.yaml",
        "results/campaign/campaign.json",
    );
}
