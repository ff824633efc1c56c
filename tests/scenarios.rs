//! Every scenario file shipped in `scenarios/` meets its own assertions with its default law.

use std::path::Path;

use cmor_harness::lockstep;
use cmor_harness::run::RunOptions;
use cmor_scenario as scenario;

#[test]
fn every_shipped_scenario_passes_its_assertions() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(files.len() >= 5, "scenarios found: {files:?}");
    let mut failures = Vec::new();
    let mut runs = 0;
    for file in &files {
        for variant in scenario::load(file).unwrap() {
            let outcome = lockstep::run(&variant, RunOptions::default()).unwrap();
            runs += 1;
            for verdict in outcome.verdicts.iter().filter(|v| !v.passed) {
                failures.push(format!(
                    "{}: {} = {:?} (limit {:?})",
                    outcome.scenario, verdict.name, verdict.value, verdict.limit
                ));
            }
        }
    }
    assert!(runs >= 38, "{runs} runs");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
