//! The EtherCAT segment against third-party MainDevices, unmodified, each in a network
//! namespace of its own over a veth pair: `drive-emulator --ethercat` on one end, the
//! MainDevice on the other. Needs root (namespaces, raw sockets) and, for SOEM, `pysoem`
//! (`.ci/run` installs it); skipped with a note where they are missing, a failure under
//! `CMOR_REQUIRE_TOOLS=1`.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use cmor_closed_loop_tests::workspace_binary;

/// A network namespace with a veth pair `ec0` (the MainDevice's) – `ec1` (the segment's),
/// deleted on drop.
struct Namespace {
    name: String,
}

impl Namespace {
    fn create(test: &str) -> Self {
        let name = format!("cmor-{test}-{}", std::process::id());
        let ip = |args: &[&str]| {
            let status = Command::new("ip").args(args).status().expect("ip");
            assert!(status.success(), "ip {args:?} failed");
        };
        ip(&["netns", "add", &name]);
        let namespace = Self { name };
        ip(&["-n", &namespace.name, "link", "add", "ec0", "type", "veth", "peer", "name", "ec1"]);
        for link in ["lo", "ec0", "ec1"] {
            ip(&["-n", &namespace.name, "link", "set", link, "up"]);
        }
        namespace
    }

    fn command(&self, program: &Path) -> Command {
        let mut command = Command::new("ip");
        command.args(["netns", "exec", &self.name]).arg(program);
        command
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "delete", &self.name]).status();
    }
}

/// The segment's program, killed on drop.
struct Segment(Child);

impl Drop for Segment {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Whether this host can run the namespace tests; says why not.
fn can_run(python_module: &str) -> bool {
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.starts_with(b"0\n"));
    let has_module =
        Command::new("python3").args(["-c", &format!("import {python_module}")]).status().is_ok_and(|s| s.success());
    let missing = match (root, has_module) {
        (false, _) => Some("root (network namespaces and raw sockets)".to_string()),
        (true, false) => Some(format!("the Python module {python_module} (pip install {python_module}; .ci/run does)")),
        (true, true) => None,
    };
    match missing {
        None => true,
        Some(what) => {
            assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "missing {what}");
            eprintln!("skipped: needs {what}");
            false
        }
    }
}

fn start_segment(namespace: &Namespace, config: &str) -> Segment {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ethercat-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join(format!("{}.toml", namespace.name));
    std::fs::write(&file, config).unwrap();
    let child = namespace
        .command(&workspace_binary("drive-emulator"))
        .args(["--ethercat", "ec1", "--config", file.to_str().unwrap(), "--duration-s", "60"])
        .stdout(Stdio::null())
        .spawn()
        .expect("drive-emulator");
    // It answers once its raw socket is open.
    std::thread::sleep(Duration::from_millis(300));
    Segment(child)
}

/// The wall: magnets pull, so the force sensors read a holding force.
const ON_THE_WALL: &str = "sync_period_s = 0.001\n[plant]\nmodel = \"physical\"\ntilt_deg = 90.0\n";

#[test]
fn soem_brings_the_segment_to_op_with_the_expected_wkc_and_a_drive_follows_its_set_point() {
    if !can_run("pysoem") {
        return;
    }
    let namespace = Namespace::create("soem");
    let _segment = start_segment(&namespace, ON_THE_WALL);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/soem_master.py");
    let output = namespace
        .command(Path::new("python3"))
        .args([script.to_str().unwrap(), "ec0", "1000"])
        .output()
        .expect("python3");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let report: serde_json::Value =
        serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: stdout {stdout} stderr {stderr}"));
    let failed: Vec<_> = report["checks"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(_, check)| check["ok"] != true)
        .map(|(name, check)| format!("{name}: {}", check["detail"]))
        .collect();
    assert!(failed.is_empty(), "SOEM's checks failed: {failed:?}\n{stderr}");
    // Nine SubDevices: four drives with outputs (2 each in an LRW) and inputs, five input-only.
    assert_eq!(report["expected_wkc"], 17);
    assert_eq!(report["wkc_ok_cycles"], 1000);
}
