//! Arrows only point down: which workspace crates each crate may depend on, read from the
//! manifests. A new dependency that points up (the bus on a core, a scenario on a runner, a
//! library on the harness) fails here rather than in a review.

use std::collections::BTreeSet;
use std::path::Path;

/// The `[dependencies]` of the crate in `dir` (relative to the workspace), dev-dependencies aside.
fn dependencies(dir: &str) -> BTreeSet<String> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(dir).join("Cargo.toml");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let manifest: toml::Table = toml::from_str(&text).unwrap();
    manifest
        .get("dependencies")
        .and_then(toml::Value::as_table)
        .map(|t| t.keys().cloned().collect())
        .unwrap_or_default()
}

fn workspace_crates(dir: &str) -> BTreeSet<String> {
    dependencies(dir).into_iter().filter(|name| name.starts_with("cmor-")).collect()
}

fn set(names: &[&str]) -> BTreeSet<String> {
    names.iter().map(|n| n.to_string()).collect()
}

#[test]
fn each_crate_depends_only_on_the_crates_below_it() {
    let allowed: [(&str, &[&str]); 13] = [
        ("protocol", &[]),
        ("noise", &[]),
        ("config-file", &[]),
        ("bus", &["cmor-protocol", "cmor-noise", "cmor-config-file"]),
        ("ethercat", &["cmor-protocol", "cmor-noise"]),
        ("realtime", &["cmor-protocol", "cmor-bus"]),
        ("controller", &["cmor-protocol", "cmor-config-file"]),
        (
            "drive-emulator",
            &["cmor-protocol", "cmor-bus", "cmor-ethercat", "cmor-noise", "cmor-config-file", "cmor-realtime"],
        ),
        ("recorder", &["cmor-protocol"]),
        (
            "scenario",
            &["cmor-protocol", "cmor-bus", "cmor-noise", "cmor-config-file", "cmor-controller", "cmor-drive-emulator"],
        ),
        ("controller/cli", &["cmor-protocol", "cmor-bus", "cmor-realtime", "cmor-controller"]),
        // The recorder (files other tools open; below everything but the protocol) writes
        // the program's pcapng capture.
        ("drive-emulator/cli", &["cmor-bus", "cmor-ethercat", "cmor-realtime", "cmor-drive-emulator", "cmor-recorder"]),
        ("can-hub", &["cmor-protocol", "cmor-bus", "cmor-realtime"]),
    ];
    for (dir, may) in allowed {
        let uses = workspace_crates(dir);
        let upward: Vec<String> = uses.difference(&set(may)).cloned().collect();
        assert!(upward.is_empty(), "{dir} depends on {upward:?}, which are not below it");
    }
}

#[test]
fn the_libraries_carry_no_program_dependencies() {
    for dir in ["controller", "drive-emulator", "bus", "ethercat", "scenario", "protocol"] {
        let uses = dependencies(dir);
        let program_only: Vec<String> =
            uses.intersection(&set(&["clap", "anyhow", "ctrlc", "tracing-subscriber"])).cloned().collect();
        assert!(program_only.is_empty(), "{dir} depends on {program_only:?}, which only its program needs");
    }
}
