//! `harness table6`: the paper's table from physical-plant runs, and a clear refusal of a
//! kinematic scenario.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

fn workspace(test: &str, plant: &str) -> (PathBuf, PathBuf) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("table6-tests").join(test);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{test}.toml"));
    let text = format!(
        r#"
name = "{test}"
duration_s = 2.0
control_period_s = 0.005
{plant}
[trajectory]
kind = "line"
heading_deg = 45.0
speed_m_s = 0.5
length_m = 2.0
"#
    );
    std::fs::write(&file, text).unwrap();
    (dir, file)
}

fn table6(file: &Path, out: &Path) -> Output {
    Command::new(HARNESS)
        .args(["table6", file.to_str().unwrap(), "--controllers", "paper-fixed-slip,shifted", "--out"])
        .arg(out)
        .output()
        .expect("harness runs")
}

#[test]
fn table6_prints_the_papers_layout_and_writes_its_json() {
    let (dir, file) = workspace(
        "two-planes",
        "[plant]\nmodel = \"physical\"\ntilt_deg = 0.0\n[sweep]\n\"plant.tilt_deg\" = [0.0, 90.0]\n",
    );
    let out = dir.join("runs");
    let output = table6(&file, &out);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("| RMSE of linear tracking (mm) | x HP | x VP | y HP | y VP |"), "{stdout}");
    assert!(stdout.contains("| improvement, shifted over paper-fixed-slip |"), "{stdout}");
    assert!(stdout.contains("| paper's experiment, with slip | 8.7 | 7.3 | 9.9 | 9.2 |"), "{stdout}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("table6.json")).unwrap()).unwrap();
    assert_eq!(json["runs"].as_array().unwrap().len(), 4);
    assert_eq!(json["table"]["cells"]["shifted"]["900"]["runs"], 1);
    assert!(out.join("table6.md").is_file());
}

#[test]
fn table6_of_a_kinematic_scenario_is_refused_with_the_reason() {
    let (dir, file) = workspace("kinematic", "");
    let output = table6(&file, &dir.join("runs"));
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("kinematic.toml") && stderr.contains("physical"), "{stderr}");
}
