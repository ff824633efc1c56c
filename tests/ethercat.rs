//! The EtherCAT segment against third-party MainDevices, unmodified, each in a network
//! namespace of its own over a veth pair: `drive-emulator --ethercat` on one end, the
//! MainDevice on the other. Needs root (namespaces, raw sockets) and, for SOEM, `pysoem`
//! (`.ci/run` installs it); skipped with a note where they are missing, a failure under
//! `CMOR_REQUIRE_TOOLS=1`.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use cmor_closed_loop_tests::workspace_binary;

/// A network namespace with a veth pair `ec0` (the MainDevice's) – `ec1` (the segment's),
/// deleted on drop.
struct Namespace {
    name: String,
    /// One namespace test at a time (see `REAL_TIME_PROGRAMS`).
    _one_at_a_time: std::sync::MutexGuard<'static, ()>,
}

impl Namespace {
    fn create(test: &str) -> Self {
        let name = format!("cmor-{test}-{}", std::process::id());
        let ip = |args: &[&str]| {
            let status = Command::new("ip").args(args).status().expect("ip");
            assert!(status.success(), "ip {args:?} failed");
        };
        let one_at_a_time = REAL_TIME_PROGRAMS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        ip(&["netns", "add", &name]);
        let namespace = Self { name, _one_at_a_time: one_at_a_time };
        // No IP on the fieldbus (IPv6 autoconfiguration's frames on the link broke ethercrab's
        // bring-ups that met them; see harness/src/ethercat_process_run.rs).
        for family in ["all", "default"] {
            let key = format!("net.ipv6.conf.{family}.disable_ipv6=1");
            ip(&["netns", "exec", &namespace.name, "sysctl", "-q", "-w", &key]);
        }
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

    /// Runs `tests/python/SCRIPT ARGS` in the namespace; the JSON report it prints, and its
    /// standard error.
    fn python(&self, script: &str, args: &[&str]) -> (serde_json::Value, String) {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python").join(script);
        let output = self.command(Path::new("python3")).arg(script).args(args).output().expect("python3");
        let stdout = String::from_utf8_lossy(&output.stdout);
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        let report =
            serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: stdout {stdout} stderr {stderr}"));
        (report, stderr)
    }
}

impl Drop for Namespace {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "delete", &self.name]).status();
    }
}

/// The segment's program, killed on drop.
struct Segment(Child);

impl Segment {
    /// Waits for the program to end by itself; its standard output.
    fn wait_with_output_keeping(&mut self) -> String {
        let mut out = String::new();
        if let Some(mut stdout) = self.0.stdout.take() {
            use std::io::Read as _;
            let _ = stdout.read_to_string(&mut out);
        }
        let _ = self.0.wait();
        out
    }
}

impl Drop for Segment {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The tests that run programs over veth take turns: two such pairs at once on a 2-core
/// machine (debug builds, a control step near a millisecond) starved ethercrab's link thread
/// and lost LRWs by the thousand. Each runs at normal priority
/// for the same reason (a SCHED_FIFO loop that falls behind starves the link it waits on).
static REAL_TIME_PROGRAMS: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn is_root() -> bool {
    Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.starts_with(b"0\n"))
}

/// Whether this host can create network namespaces (root); says why not.
fn can_create_namespaces() -> bool {
    if is_root() {
        return true;
    }
    assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "missing root (network namespaces and raw sockets)");
    eprintln!("skipped: needs root (network namespaces and raw sockets)");
    false
}

/// Whether this host can run the namespace tests; says why not.
fn can_run(python_module: &str) -> bool {
    let root = is_root();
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

/// Every check of a script's report passed; says which did not.
fn assert_checks_passed(report: &serde_json::Value, stderr: &str) {
    let failed: Vec<_> = report["checks"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(_, check)| check["ok"] != true)
        .map(|(name, check)| format!("{name}: {}", check["detail"]))
        .collect();
    assert!(failed.is_empty(), "SOEM's checks failed: {failed:?}\n{stderr}");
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
    let esi = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/cmor-ethercat.xml");
    let (report, stderr) = namespace.python("soem_master.py", &["ec0", "1000", esi.to_str().unwrap()]);
    assert_checks_passed(&report, &stderr);
    assert!(report["checks"]["esi_matches_what_soem_read_and_mapped"]["ok"] == true, "the ESI was checked");
    // Nine SubDevices: four drives with outputs (2 each in an LRW) and inputs, five input-only.
    assert_eq!(report["expected_wkc"], 17);
    assert_eq!(report["wkc_ok_cycles"], 1000);
}

/// The robot with its yaw-rate gyro (`[network.nodes] gyro`): SOEM finds a tenth SubDevice, as
/// the ESI describes it, and reads its yaw rate and integrated angle every cycle, the rate the
/// angle's slope.
#[test]
fn soem_finds_the_gyro_as_a_tenth_sub_device_and_reads_its_rate_and_angle() {
    if !can_run("pysoem") {
        return;
    }
    let namespace = Namespace::create("soem-gyro");
    let _segment = start_segment(&namespace, &format!("{ON_THE_WALL}[network.nodes]\ngyro = 0x22\n"));
    let esi = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/cmor-ethercat.xml");
    let (report, stderr) = namespace.python("soem_master.py", &["ec0", "1000", esi.to_str().unwrap(), "gyro"]);
    eprintln!("the gyro as SOEM read it: {}", report["gyro"]);
    assert_checks_passed(&report, &stderr);
    assert!(report["checks"]["gyro_rate_is_its_angles_slope"]["ok"] == true, "the gyro was read");
    // One more input-only SubDevice than the robot without it.
    assert_eq!(report["expected_wkc"], 18);
    assert_eq!(report["wkc_ok_cycles"], 1000);
}

/// A cable break behind the last drive from 3 s to 4 s of the segment's time (`segment_faults`
/// in its configuration), a second into SOEM's cycles.
const CABLE_BREAK_BEHIND_THE_DRIVES: &str = "sync_period_s = 0.001
[[segment_faults]]
start_s = 3.0
end_s = 4.0
[segment_faults.what]
kind = \"cable_break\"
after = 3
";

#[test]
fn soem_sees_a_cable_break_as_the_working_counter_of_the_sub_devices_before_it() {
    if !can_run("pysoem") {
        return;
    }
    let namespace = Namespace::create("soem-break");
    let _segment = start_segment(&namespace, CABLE_BREAK_BEHIND_THE_DRIVES);
    let (report, _) = namespace.python("soem_cable_break.py", &["ec0", "5"]);
    assert_eq!((report["found"].as_u64(), report["op"].as_bool()), (Some(9), Some(true)), "{report}");
    assert_eq!(report["expected_wkc"], 17);
    // Every frame came back; while the cable was cut, with what the four drives count (3 each
    // in the LRW: their outputs written, their inputs read), and the whole segment's again once
    // it was mended (the sensors behind have no outputs, so no watchdog took them out of OP).
    let runs: Vec<(i64, u64)> = report["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|run| (run[0].as_i64().unwrap(), run[1].as_u64().unwrap()))
        .collect();
    eprintln!("SOEM's working counters, in runs of cycles: {runs:?}");
    let values: Vec<i64> = runs.iter().map(|run| run.0).collect();
    assert_eq!(values, [17, 12, 17], "working counters SOEM saw, in runs: {runs:?}");
    assert!(runs[1].1 > 100, "the break lasted a second: {runs:?}");
}

/// Drive 0 faults with over-current 3 s into the segment's time (a second or so into SOEM's
/// cycles), on a segment whose drives signal CoE emergencies.
const DRIVE_FAULT_WITH_EMERGENCIES: &str = "sync_period_s = 0.001
[ethercat]
coe_emergencies = true
[[segment_faults]]
start_s = 3.0
[segment_faults.what]
kind = \"drive_fault\"
position = 0
error_code = 0x2310
";

#[test]
fn soem_hands_a_drive_faults_coe_emergency_and_its_reset_to_the_emergency_callback() {
    if !can_run("pysoem") {
        return;
    }
    let namespace = Namespace::create("soem-emcy");
    let _segment = start_segment(&namespace, DRIVE_FAULT_WITH_EMERGENCIES);
    let (report, stderr) = namespace.python("soem_emergency.py", &["ec0", "4"]);
    eprintln!("SOEM and the drive fault: {report}");
    assert_eq!((report["found"].as_u64(), report["op"].as_bool()), (Some(9), Some(true)), "{report} {stderr}");
    let states: Vec<&str> = report["states"].as_array().unwrap().iter().map(|run| run[0].as_str().unwrap()).collect();
    let fault = states.iter().position(|s| *s == "fault").unwrap_or_else(|| panic!("never in fault: {states:?}"));
    assert!(states[..fault].contains(&"operation_enabled"), "enabled before the fault: {states:?}");
    assert_eq!(states.last(), Some(&"operation_enabled"), "enabled again after the reset: {states:?}");
    // The emergency of the fault (error register: generic error), then the reset's, code 0.
    let emergencies: Vec<(u64, u64)> = report["emergencies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e["error_code"].as_u64().unwrap(), e["error_reg"].as_u64().unwrap()))
        .collect();
    assert_eq!(emergencies, [(0x2310, 0x01), (0x0000, 0x00)], "{report}");
    assert_eq!(report["error_code_read"], 0x2310, "0x603F read by SDO in fault");
    // In *fault* the reaction has stopped the wheel: below the drive's standstill, 0.01 rad/s
    // (10 counts of 0.001 rad/s).
    let at_rest = report["max_abs_velocity_in_fault"].as_u64().is_some_and(|v| v < 10);
    assert!(at_rest, "the fault reaction had stopped the wheel: {report}");
}

/// The wall, with 32-byte drive mailboxes: the drive's name (17 bytes) no longer fits a normal
/// SDO upload, and its object list (17 objects) no longer fits one SDO information answer.
const SMALL_MAILBOXES: &str =
    "sync_period_s = 0.001\n[plant]\nmodel = \"physical\"\ntilt_deg = 90.0\n[ethercat]\ndrive_mailbox_bytes = 32\n";

#[test]
fn soem_reads_small_mailbox_drives_by_segmented_sdo_and_fragmented_sdo_information() {
    if !can_run("pysoem") {
        return;
    }
    let namespace = Namespace::create("soem-small");
    let _segment = start_segment(&namespace, SMALL_MAILBOXES);
    let (report, stderr) = namespace.python("soem_master.py", &["ec0", "300"]);
    assert_checks_passed(&report, &stderr);
    // Read whole: the name by a segmented upload, the list from its fragments.
    assert_eq!(report["checks"]["sdo_device_name"]["detail"], "CMo-R wheel drive");
    assert_eq!(report["sdo_information_objects"], cmor_ethercat::robot::drive_dictionary(1).objects().len());
}

// --- ethercrab, in process ------------------------------------------------------------------

use std::future::Future;
use std::pin::Pin;
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Instant;

use cmor_drive_emulator::{EmulatorFile, EthercatHardware};
use cmor_ethercat::al::AlState;
use cmor_ethercat::robot::Cia402Drive;
use ethercrab::{MainDevice, MainDeviceConfig, PduRx, PduStorage, PduTx, Timeouts, std::ethercat_now};

static PDU_STORAGE: PduStorage<16, { PduStorage::element_size(1100) }> = PduStorage::new();

/// ethercrab's frames handed to the segment as bytes and its answers handed back: the
/// in-process transport, ethercrab's own PDU loop unchanged on the MainDevice side.
struct InProcessLink {
    tx: PduTx<'static>,
    rx: PduRx<'static>,
    hardware: Arc<Mutex<EthercatHardware>>,
    start: Instant,
    frames: Arc<Mutex<u64>>,
}

impl Future for InProcessLink {
    type Output = ();

    fn poll(mut self: Pin<&mut Self>, context: &mut Context<'_>) -> Poll<()> {
        self.tx.replace_waker(context.waker());
        while let Some(frame) = self.tx.next_sendable_frame() {
            let mut answer = None;
            let (hardware, now) = (Arc::clone(&self.hardware), self.start.elapsed());
            frame
                .send_blocking(|bytes| {
                    let mut buffer = bytes.to_vec();
                    let passage = hardware.lock().unwrap().process(&mut buffer, now).expect("a well-formed frame");
                    // A lost frame gets no answer; ethercrab times it out.
                    answer = (passage == cmor_ethercat::Passage::Returned).then_some(buffer);
                    Ok(bytes.len())
                })
                .expect("send");
            if let Some(answer) = answer {
                self.rx.receive_frame(&answer).expect("ethercrab takes the answer");
                *self.frames.lock().unwrap() += 1;
            }
        }
        Poll::Pending
    }
}

#[test]
fn ethercrab_brings_the_segment_to_op_names_and_identifies_its_sub_devices_and_reads_coe() {
    let config = EmulatorFile::from_text(ON_THE_WALL, Path::new("ethercrab.toml")).unwrap();
    let hardware = Arc::new(Mutex::new(EthercatHardware::new(config).unwrap()));
    let runtime = tokio::runtime::Builder::new_current_thread().enable_time().build().unwrap();
    runtime.block_on(async {
        let (tx, rx, pdu_loop) = PDU_STORAGE.try_split().expect("split once");
        let frames = Arc::new(Mutex::new(0));
        let start = Instant::now();
        tokio::spawn(InProcessLink { tx, rx, hardware: Arc::clone(&hardware), start, frames: Arc::clone(&frames) });
        let main_device = MainDevice::new(pdu_loop, Timeouts::default(), MainDeviceConfig::default());
        let group = main_device.init_single_group::<16, 256>(ethercat_now).await.expect("init_single_group");
        assert_eq!(group.len(), 9);
        let names: Vec<String> = group.iter(&main_device).map(|s| s.name().to_string()).collect();
        assert_eq!(&names[..4], ["CMo-R wheel drive"; 4]);
        assert_eq!(&names[4..8], ["CMo-R magnet force sensor"; 4]);
        assert_eq!(names[8], "CMo-R pose source");
        let drive_product = cmor_protocol::drive_profile::DriveProfile::Cmor.facts().product_code;
        let identities: Vec<_> = group.iter(&main_device).map(|s| s.identity()).collect();
        assert!(identities[..4].iter().all(|i| i.product_id == drive_product), "{identities:?}");
        assert_eq!(identities.iter().map(|i| i.serial).collect::<Vec<_>>(), [1, 2, 3, 4, 1, 2, 3, 4, 1]);
        let drive = group.subdevice(&main_device, 0).unwrap();
        assert_eq!(drive.sdo_read::<u32>(0x1000, 0).await.unwrap(), cmor_protocol::drive_dictionary::DEVICE_TYPE);
        assert_eq!(drive.sdo_read::<u32>(0x1018, 2).await.unwrap(), drive_product);
        assert_eq!(drive.sdo_read::<u8>(0x1C12, 0).await.unwrap(), 1);
        // SDO information: the object list and its count, as the drive's dictionary has them.
        let objects: Vec<u16> =
            hardware.lock().unwrap().segment().sub_devices()[0].dictionary().objects().keys().copied().collect();
        let listed = drive.sdo_info_object_description_list(ethercrab::ObjectDescriptionListQuery::All).await;
        assert_eq!(listed.expect("OD list").expect("a drive has CoE").to_vec(), objects);
        let counts = drive.sdo_info_object_quantities().await.expect("OD list counts").expect("CoE");
        assert_eq!(usize::from(counts.all), objects.len());

        let group = group.into_op(&main_device).await.expect("PREOP → OP");
        let mut wkcs = std::collections::BTreeMap::new();
        let mut velocity = 0;
        for k in 0..600 {
            let response = group.tx_rx(&main_device).await.expect("tx_rx");
            *wkcs.entry(response.working_counter).or_insert(0) += 1;
            let controlword: u16 = match k / 20 {
                0 => 0x0006,
                1 => 0x0007,
                _ => 0x000F,
            };
            // All four wheels at 3 rad/s: the robot drives straight on.
            for position in 0..4 {
                let drive = group.subdevice(&main_device, position).unwrap();
                let mut outputs = drive.outputs_raw_mut();
                outputs[0..2].copy_from_slice(&controlword.to_le_bytes());
                outputs[2..6].copy_from_slice(&3000i32.to_le_bytes());
            }
            let drive = group.subdevice(&main_device, 0).unwrap();
            let inputs = drive.inputs_raw();
            velocity = i32::from_le_bytes([inputs[2], inputs[3], inputs[4], inputs[5]]);
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        // Every cycle the same working counter: the process image's LRW, 2 per drive with
        // outputs and 1 per SubDevice with inputs.
        assert_eq!(wkcs.len(), 1, "{wkcs:?}");
        let (wkc, _) = wkcs.into_iter().next().unwrap();
        assert_eq!(wkc, 2 * 4 + 9);
        assert!((velocity - 3000).abs() < 150, "the wheel reached {velocity} of 3000 (0.001 rad/s)");
        assert!(*frames.lock().unwrap() > 600);

        // The MainDevice goes quiet (its program hangs, its cable is pulled): no more frames.
        // The drives' SyncManager watchdogs take them out of OP, their abort connection option
        // is a quick stop, and the robot itself — the plant's truth, not what a drive reports —
        // comes to rest.
        let mut hardware = hardware.lock().unwrap();
        let quiet_from = start.elapsed();
        let speed = |hardware: &EthercatHardware| hardware.plant().body_velocity().speed_m_s.abs();
        assert!(speed(&hardware) > 0.05, "moving before: {} m/s", speed(&hardware));
        let mut at_rest = None;
        for ms in 1..=1_000 {
            hardware.advance(quiet_from + Duration::from_millis(ms));
            if at_rest.is_none() && speed(&hardware) < 0.001 {
                at_rest = Some(ms);
            }
        }
        let at_rest = at_rest.expect("the robot never came to rest");
        eprintln!("MainDevice quiet: the robot's true speed below 1 mm/s after {at_rest} ms");
        // The 100 ms watchdog, the 30 ms quick-stop ramp from 3 rad/s at 100 rad/s² (0.3 → 0.03
        // m/s), then the body settling on its tyres with the wheels held (about 220 ms to 1 mm/s
        // on the wall); the same bound as the CAN safe stops'.
        assert!(at_rest <= 500, "at rest only after {at_rest} ms");
        assert!(speed(&hardware) < 0.001, "and stays there");
        for drive in &mut hardware.segment_mut().sub_devices_mut()[..4] {
            assert_eq!(drive.state(), AlState::SafeOp);
            assert_eq!(drive.esc().register16(cmor_ethercat::registers::AL_STATUS_CODE), 0x001B);
            let application = cmor_ethercat::robot::application_as::<Cia402Drive>(drive.application_mut()).unwrap();
            assert_eq!(application.state(), cmor_protocol::cia402::State::SwitchOnDisabled);
        }
    });
    // ethercrab set the distributed clocks up by itself (every ESC says it has DC): a receive
    // time latch, each SubDevice's offset and propagation delay, 10 000 FRMW of static drift
    // compensation. Its system times now agree: SubDevice k's clock plus its delay reads what
    // the reference (the first) reads, to within what the 1 µs hops allow.
    let hardware = hardware.lock().unwrap();
    let sub_devices = hardware.segment().sub_devices();
    let delay_ns = |sub_device: &cmor_ethercat::SubDevice| {
        let memory = sub_device.esc().memory();
        u32::from_le_bytes(memory[0x0928..0x092C].try_into().unwrap()) as i64
    };
    assert!(hardware.segment().frames() > 10_000, "{} frames: no drift compensation", hardware.segment().frames());
    let t = 5_000_000_000;
    let reference = sub_devices[0].esc().system_time_ns(t) as i64;
    for (k, sub_device) in sub_devices.iter().enumerate().skip(1) {
        let delay = delay_ns(sub_device);
        assert!((delay - 1_000 * k as i64).abs() <= 10, "SubDevice {k}: propagation delay {delay} ns");
        let system = sub_device.esc().system_time_ns(t) as i64;
        assert!((system + delay - reference).abs() < 1_000, "SubDevice {k}: {system} + {delay} vs {reference}");
    }
}

// --- the controller program as the MainDevice, over veth --------------------------------------

#[test]
fn the_controller_program_tracks_over_veth_as_the_segments_main_device_and_stops_the_robot() {
    if !can_create_namespaces() {
        return;
    }
    let namespace = Namespace::create("two-process");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("ethercat-tests");
    std::fs::create_dir_all(&dir).unwrap();
    let emulator_file = dir.join(format!("{}.emulator.toml", namespace.name));
    std::fs::write(&emulator_file, ON_THE_WALL).unwrap();
    let controller_file = dir.join(format!("{}.controller.toml", namespace.name));
    let mission = "control_period_s = 0.001\n[supervisor]\nplane_tilt_deg = 90.0\n[trajectory]\nkind = \"line\"\nheading_deg = 0.0\nspeed_m_s = 0.5\nlength_m = 2.0\n";
    std::fs::write(&controller_file, mission).unwrap();
    // The segment runs until the test ends it, a second after the controller has gone (however
    // long the bring-up took), so that what it reports at its end is the robot left to itself.
    let segment = namespace
        .command(&workspace_binary("drive-emulator"))
        .args(["--ethercat", "ec1", "--config", emulator_file.to_str().unwrap(), "--fifo", "70"])
        .stdout(Stdio::piped())
        .spawn()
        .expect("drive-emulator");
    let segment = Segment(segment);
    std::thread::sleep(Duration::from_millis(300));
    let controller = namespace
        .command(&workspace_binary("controller"))
        .args(["--ethercat", "ec0", "--config", controller_file.to_str().unwrap(), "--duration-s", "3", "--fifo", "80"])
        .output()
        .expect("controller");
    let stderr = String::from_utf8_lossy(&controller.stderr);
    assert!(controller.status.success(), "{stderr}");
    let report: serde_json::Value =
        serde_json::from_slice(&controller.stdout).unwrap_or_else(|e| panic!("{e}: {stderr}"));
    // The robot left to itself for a second, then the segment's end (SIGTERM: it reports).
    let mut segment = segment;
    std::thread::sleep(Duration::from_secs(1));
    let _ = Command::new("kill").args(["-TERM", &segment.0.id().to_string()]).status();
    let segment_out = segment.wait_with_output_keeping();
    let truth: serde_json::Value =
        serde_json::from_str(segment_out.trim()).unwrap_or_else(|e| panic!("{e}: {segment_out}"));
    eprintln!(
        "two processes over veth at 1 kHz: {} cycles, EtherCAT {}, cycle start jitter {}, cycle (LRW round trip and control) {}, {} deadlines missed; drives at rest {}s after the stop; the robot's true speed at the end {} m/s at x = {} m",
        report["timing"]["cycles"],
        report["ethercat"],
        report["timing"]["start_jitter"],
        report["timing"]["compute"],
        report["timing"]["deadline_misses"],
        report["drives_at_rest_after_s"],
        truth["truth"]["speed_m_s"],
        truth["truth"]["x_m"],
    );
    // The mission ran: tracking most of the 3 s, and the stop was the one asked for (a lost
    // working counter would have stopped it for that).
    assert_eq!(report["phase"], "safe stop: stop requested", "{report}");
    assert!(report["tracking_cycles"].as_u64().unwrap() > 2_500, "{report}");
    assert!(report["ethercat"]["good_cycles"].as_u64().unwrap() > 2_900, "{report}");
    // The robot moved along its line, then stopped: its true speed, from the plant.
    assert!(truth["truth"]["x_m"].as_f64().unwrap() > 0.5, "{truth}");
    assert!(truth["truth"]["speed_m_s"].as_f64().unwrap().abs() < 0.001, "{truth}");
    assert!(report["drives_at_rest_after_s"].as_f64().is_some_and(|s| s <= 0.5), "{report}");
}

// --- a captured bring-up, replayed -------------------------------------------------------------

/// `tests/captures/soem-bring-up.pcapng`: what SOEM (pysoem 1.1.13, `soem_master.py ec0 300`)
/// sent the segment and what came back, captured once by `drive-emulator --ethercat ec1
/// --config tests/captures/soem-bring-up.emulator.toml --capture …`. Fed to a fresh segment at
/// the captured times, every request gets the answer it got then, byte for byte: the model's
/// behaviour on SOEM's real bring-up sequence (scan, SII, mailbox, CoE SDO and SDO information,
/// mapping, distributed clocks and SYNC0, state changes, cyclic data) is pinned, without SOEM.
#[test]
fn a_captured_soem_bring_up_replays_to_the_answers_it_got() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("captures");
    let capture = std::fs::read(dir.join("soem-bring-up.pcapng")).unwrap();
    let frames = cmor_recorder::pcapng::read(&capture).unwrap();
    let config_path = dir.join("soem-bring-up.emulator.toml");
    let config = EmulatorFile::load(&config_path).unwrap();
    let mut hardware = EthercatHardware::new(config).unwrap();
    let mut replayed = 0;
    let mut reached_op = false;
    let mut most_sync0_events = 0;
    let mut pairs = frames.iter().peekable();
    while let Some((time_us, request)) = pairs.next() {
        assert_eq!(request[6] & 0x02, 0, "a request from the MainDevice");
        let (_, answer) = pairs.next().expect("every request was answered");
        let mut frame = request.clone();
        assert_eq!(
            hardware.process(&mut frame, Duration::from_micros(*time_us)).unwrap(),
            cmor_ethercat::Passage::Returned
        );
        assert_eq!(&frame, answer, "answer {replayed} (request at {time_us} µs) differs");
        replayed += 1;
        reached_op |= hardware.segment().sub_devices().iter().all(|s| s.state() == AlState::Op);
        most_sync0_events = most_sync0_events.max(hardware.segment().sub_devices()[0].sync0_events());
    }
    assert!(replayed > 400, "{replayed} requests");
    // The bring-up got the whole segment to OP, and the script's last request took it to INIT.
    assert!(reached_op, "never all in OP");
    // SOEM's dc_sync started SYNC0 on the drives: at 1 ms, one event per millisecond of OP.
    assert!(most_sync0_events > 100, "{most_sync0_events} SYNC0 events on drive FL");
    assert!(hardware.segment().sub_devices().iter().all(|s| s.state() == AlState::Init));
}

// --- harness run --ethercat: the two programs over veth, by the harness ------------------------

/// `harness run FILE --ethercat` into a fresh folder; its exit status, output and the run's
/// result.
fn harness_over_veth(scenario: &str, out: &str) -> (std::process::Output, Option<serde_json::Value>, PathBuf) {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(out);
    let _ = std::fs::remove_dir_all(&out);
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(scenario); // (or absolute)
    let output = Command::new(workspace_binary("harness"))
        .args(["run", file.to_str().unwrap(), "--ethercat", "--out", out.to_str().unwrap()])
        .output()
        .expect("harness");
    let result = std::fs::read_dir(&out).ok().and_then(|mut runs| {
        let run = runs.next()?.ok()?.path();
        serde_json::from_slice(&std::fs::read(run.join("result.json")).ok()?).ok()
    });
    (output, result, out)
}

#[test]
fn harness_run_ethercat_stops_a_faulted_drive_over_veth_and_the_robot_truly_comes_to_rest() {
    if !can_create_namespaces() {
        return;
    }
    let _one_at_a_time = REAL_TIME_PROGRAMS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    // The shipped scenario with its fault at 12 s rather than 5 s: the bring-up of debug builds
    // on a busy 2-core machine was seen to take 6.6 s, and the fault must come while tracking.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ethercat/faults/drive-fault.toml");
    let text = std::fs::read_to_string(shipped).unwrap();
    let later = text.replace("duration_s = 8.0", "duration_s = 15.0").replace("start_s = 5.0", "start_s = 12.0");
    assert_ne!(later, text);
    let scenario = Path::new(env!("CARGO_TARGET_TMPDIR")).join("drive-fault-later.toml");
    std::fs::write(&scenario, later).unwrap();
    let (output, result, out) = harness_over_veth(scenario.to_str().unwrap(), "over-veth");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "{stdout}\n{stderr}");
    let metrics = &result.expect("a result.json")["metrics"];
    eprintln!("over veth: {}", metrics["ethercat"]);
    assert_eq!(metrics["ethercat"]["link"], "veth");
    // (How many LRWs came back is timing, on a shared machine: reported, not asserted.)
    eprintln!("LRWs lost over veth: {}", metrics["ethercat"]["cycles_lost"]);
    // The drive's fault at 5 s, seen on the next cycles, and the robot's true speed (the
    // emulator's ground truth, not the controller's belief) at rest after it.
    assert_eq!(metrics["reaction"], "safe_stop");
    assert!(metrics["detection_s"].as_f64().unwrap() <= 0.01, "{metrics}");
    let at_rest_s = metrics["at_rest_after_fault_s"].as_f64().expect("the robot came to rest");
    eprintln!("true speed at rest {at_rest_s:.3} s after the drive fault");
    assert!(at_rest_s < 1.0, "{metrics}");
    // The link went into the recording, and tshark's EtherCAT dissector reads it.
    let run = std::fs::read_dir(&out).unwrap().next().unwrap().unwrap().path();
    assert!(!run.join("robot.candump.log").exists(), "no CAN log of an EtherCAT run");
    let tshark = Command::new("tshark")
        .args(["-r", run.join("ethercat.pcapng").to_str().unwrap()])
        .args(["-Y", "ecat.sub2.cmd == 0x0c && eth.src == 12:10:10:10:10:10", "-T", "fields", "-e", "ecat.sub2.cnt"])
        .output();
    if let Ok(tshark) = tshark {
        let counts = String::from_utf8_lossy(&tshark.stdout);
        let lrw_answers_at_17 = counts.lines().filter(|l| l.trim() == "17").count();
        let complete = metrics["ethercat"]["cycles_complete"].as_u64().unwrap();
        assert!(complete > 1_000, "{}", metrics["ethercat"]);
        // Every complete cycle's answer is in the recording, as tshark reads it.
        assert!(lrw_answers_at_17 as u64 >= complete, "LRW answers with WKC 17: {lrw_answers_at_17} of {complete}");
    } else {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "missing tshark");
    }
    // Its namespace is gone.
    let namespaces = Command::new("ip").args(["netns", "list"]).output().unwrap();
    assert!(!String::from_utf8_lossy(&namespaces.stdout).contains("cmor-hil-"), "a namespace left behind");
}

#[test]
fn harness_run_ethercat_without_the_privileges_says_which_it_lacks() {
    if !is_root() || Command::new("setpriv").arg("--version").output().is_err() {
        eprintln!("skipped: needs root to drop its privileges with setpriv");
        return;
    }
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("unprivileged");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let _ = Command::new("chmod").args(["777", out.to_str().unwrap()]).status();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/ethercat/lines.toml");
    // As nobody, with no capabilities at all.
    let output = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups", "--inh-caps=-all"])
        .arg(workspace_binary("harness"))
        .args(["run", file.to_str().unwrap(), "--ethercat", "--no-record", "--out", out.to_str().unwrap()])
        .output()
        .expect("setpriv");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("needs root, or the capabilities CAP_SYS_ADMIN, CAP_NET_ADMIN and CAP_NET_RAW")
            && stderr.contains("lacks CAP_SYS_ADMIN, CAP_NET_ADMIN, CAP_NET_RAW"),
        "{stderr}"
    );
}

#[test]
fn harness_run_ethercat_refuses_a_can_scenario_naming_its_bus() {
    let (output, _, _) = harness_over_veth("scenarios/paper-circle.toml", "can-over-veth");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(stderr.contains("the scenario needs [bus] kind = \"ethercat\""), "{stderr}");
}
