//! `harness run --live`: a real Foxglove WebSocket client (Foxglove's `@foxglove/ws-protocol`
//! under node, tests/node/foxglove_live_client.js) watches a lockstep run served by the
//! Foxglove SDK: every channel advertised with its schema, every message of every channel
//! received and decoded by its encoding (JSON, and protobuf through the channel's
//! FileDescriptorSet for the 3-D scene), and the run's results unchanged by being watched.

use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use cmor_recorder::messages::{PoseInFrame, planar};
use cmor_recorder::read_recording;
use cmor_recorder::topics::Topic;
use prost::Message as _;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FileDescriptorSet};

const HARNESS: &str = env!("CARGO_BIN_EXE_harness");

fn node_client() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/node");
    let installed = dir.join("node_modules/@foxglove/ws-protocol").is_dir();
    let node = Command::new("node").arg("--version").output().is_ok_and(|o| o.status.success());
    if !(installed && node) {
        assert!(
            std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(),
            "node and tests/node's packages are required (CMOR_REQUIRE_TOOLS) but missing"
        );
        eprintln!("skipped: node, and `npm ci` in tests/node (.ci/run does both)");
        return None;
    }
    Some(dir.join("foxglove_live_client.js"))
}

fn scenario(dir: &Path) -> PathBuf {
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join("watched.toml");
    std::fs::write(
        &file,
        "name = \"watched\"\nduration_s = 2.0\ncontrol_period_s = 0.005\nseed = 3\n\
         [plant]\nmodel = \"physical\"\ntilt_deg = 60.0\n\
         [trajectory]\nkind = \"line\"\nheading_deg = 30.0\nspeed_m_s = 0.5\nlength_m = 2.0\n",
    )
    .unwrap();
    file
}

fn result(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("result.json")).unwrap()).unwrap()
}

#[test]
fn a_foxglove_client_receives_and_decodes_every_channel_of_a_live_run_and_watching_changes_nothing() {
    let Some(client) = node_client() else { return };
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("live-tests/watched");
    let file = scenario(&dir);
    let unwatched = dir.join("unwatched");
    let output = Command::new(HARNESS)
        .args(["run", file.to_str().unwrap(), "--out", unwatched.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));

    // Watched: paced at 4× real time, started once the viewer has subscribed.
    let watched = dir.join("watched");
    let mut harness = Command::new(HARNESS)
        .args(["run", file.to_str().unwrap(), "--out", watched.to_str().unwrap()])
        .args(["--live", "127.0.0.1:0", "--wait-for-viewer", "--pace", "4"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(harness.stderr.take().unwrap());
    let mut url = None;
    let mut said = String::new();
    for _ in 0..10 {
        let mut line = String::new();
        if stderr.read_line(&mut line).unwrap() == 0 {
            break;
        }
        said += &line;
        if let Some(at) = line.find("ws://") {
            url = line[at..].split_whitespace().next().map(str::to_string);
            break;
        }
    }
    let Some(url) = url else {
        let _ = harness.kill();
        panic!("no live address in the harness's output: {said}");
    };
    let viewer = Command::new("node").arg(&client).args([url.as_str(), "60"]).output().unwrap();
    let status = harness.wait().unwrap();
    assert!(status.success(), "the watched run failed: {said}");
    assert!(viewer.status.success(), "{}", String::from_utf8_lossy(&viewer.stderr));
    let seen: serde_json::Value = serde_json::from_slice(&viewer.stdout).unwrap();
    assert_eq!(seen["decodeErrors"], serde_json::json!([]), "{}", seen["decodeErrors"]);
    assert_eq!(seen["server"], "cmor-hil harness");

    // Every recorded topic is advertised with its schema, the 3-D scene's two among them.
    let channels = seen["channels"].as_array().unwrap();
    let advertised = |topic: &str| channels.iter().find(|c| c["topic"] == topic).cloned();
    for topic in Topic::ALL {
        let channel = advertised(topic.name()).unwrap_or_else(|| panic!("{} not advertised", topic.name()));
        assert_eq!(channel["encoding"], "protobuf", "{channel}");
        assert_eq!(channel["schemaEncoding"], "protobuf", "{channel}");
        assert_eq!(channel["schemaName"], topic.schema_name(), "{channel}");
    }
    for (topic, schema) in [("/scene", "foxglove.SceneUpdate"), ("/tf", "foxglove.FrameTransforms")] {
        let channel = advertised(topic).unwrap_or_else(|| panic!("{topic} not advertised"));
        assert_eq!((channel["encoding"].as_str(), channel["schemaName"].as_str()), (Some("protobuf"), Some(schema)));
    }

    // The viewer got every message the recording holds, topic by topic.
    let run = watched.join("watched.compensated");
    let recording = read_recording(&run.join("recording.mcap")).unwrap();
    let counts = &seen["counts"];
    for topic in Topic::ALL {
        let recorded = recording.count(topic) as u64;
        assert_eq!(counts[topic.name()].as_u64().unwrap_or(0), recorded, "{}", topic.name());
    }
    assert!(recording.count(Topic::RobotBus) > 1000 && recording.count(Topic::DriveStates) > 0);
    // The scene: the robot stands where the truth last put it, on a plane tilted by 60°.
    assert!(counts["/scene"].as_u64().unwrap() >= 2, "{counts}");
    assert!(counts["/tf"].as_u64().unwrap() >= 90, "one transform per 20 ms of the 2 s run: {counts}");
    let transforms = &seen["last"]["/tf"]["message"]["transforms"];
    let robot = transforms.as_array().unwrap().iter().find(|t| t["child_frame_id"] == "robot").unwrap();
    let (_, truth) = recording.decode::<PoseInFrame>(Topic::TruePose).unwrap().pop().unwrap();
    let (true_x_m, true_y_m, _) = planar(&truth);
    let dx = robot["translation"]["x"].as_f64().unwrap() - true_x_m;
    let dy = robot["translation"]["y"].as_f64().unwrap() - true_y_m;
    assert!(dx.hypot(dy) < 0.02, "last transform {robot} against the last true pose {truth:?}");
    let plane = transforms.as_array().unwrap().iter().find(|t| t["child_frame_id"] == "plane").unwrap();
    let tilt_rad = 2.0 * plane["rotation"]["x"].as_f64().unwrap().atan2(plane["rotation"]["w"].as_f64().unwrap());
    assert!((tilt_rad.to_degrees() - 60.0).abs() < 1e-9, "{plane}");
    let entities: Vec<&str> = seen["last"]["/scene"]["message"]["entities"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    assert_eq!(entities, ["plane", "robot"]);

    // Watching changed nothing: the same metrics and verdicts as the unwatched run.
    let (quiet, live) = (result(&unwatched.join("watched.compensated")), result(&run));
    assert_eq!(quiet["metrics"], live["metrics"]);
    assert_eq!(quiet["verdicts"], live["verdicts"]);
    assert_eq!(live["passed"], true);
}

#[test]
fn a_bad_pace_is_a_clear_cli_error() {
    let output = Command::new(HARNESS).args(["run", "scenarios/paper-circle.toml", "--pace", "0"]).output().unwrap();
    assert_eq!(output.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("is not a pace"), "{stderr}");
}

/// Every panel of the mosaic has its config; every message path of docs/foxglove-layout.json
/// names a channel the live view advertises and, for the recording's topics, a field its
/// schema has (array indices and `{field=="value"}` filters included).
#[test]
fn the_foxglove_layout_names_only_channels_and_fields_the_run_has() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/foxglove-layout.json");
    let layout: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let configs = layout["configById"].as_object().unwrap();
    fn panels(node: &serde_json::Value, out: &mut Vec<String>) {
        match node {
            serde_json::Value::String(id) => out.push(id.clone()),
            node => {
                panels(&node["first"], out);
                panels(&node["second"], out);
            }
        }
    }
    let mut shown = Vec::new();
    panels(&layout["layout"], &mut shown);
    shown.sort();
    let mut configured: Vec<String> = configs.keys().cloned().collect();
    configured.sort();
    assert_eq!(shown, configured, "panels in the mosaic against panels configured");

    // The message paths: plot series, state transitions, raw messages, logs, 3-D topics.
    let mut paths = Vec::new();
    for (id, config) in configs {
        for series in config["paths"].as_array().into_iter().flatten() {
            paths.push((id.clone(), series["value"].as_str().unwrap().to_string()));
        }
        for key in ["topicPath", "topicToRender"] {
            if let Some(topic) = config[key].as_str() {
                paths.push((id.clone(), topic.to_string()));
            }
        }
        if let Some(x) = config["xAxisPath"]["value"].as_str() {
            paths.push((id.clone(), x.to_string()));
        }
        for topic in config["topics"].as_object().into_iter().flat_map(|t| t.keys()) {
            paths.push((id.clone(), topic.clone()));
        }
    }
    assert!(paths.len() > 20, "{paths:?}");
    let mut topics_used = std::collections::BTreeSet::new();
    for (panel, path) in &paths {
        // The topic is the longest channel name the path starts with.
        let topic = Topic::ALL.into_iter().filter(|t| path.starts_with(t.name())).max_by_key(|t| t.name().len());
        let Some(topic) = topic else { panic!("{panel}: `{path}` names no channel") };
        topics_used.insert(topic.name());
        let descriptors = FileDescriptorSet::decode(&*topic.schema()).unwrap();
        let mut message = message_type(&descriptors, &format!(".{}", topic.schema_name()));
        let mut rest = &path[topic.name().len()..];
        if let Some(filtered) = rest.strip_prefix('{') {
            let (filter, after) = filtered.split_once('}').unwrap();
            let (field, value) = filter.split_once("==").unwrap();
            let field = message.field.iter().find(|f| f.name() == field);
            let field = field.unwrap_or_else(|| panic!("{panel}: filter on `{filter}`, which {} lacks", topic.name()));
            // Foxglove reads a protobuf enum as its number: a filter names one of its values.
            if field.r#type() == Type::Enum {
                let number: i32 = value.parse().unwrap_or_else(|_| panic!("{panel}: `{filter}`: not a number"));
                let values = enum_values(&descriptors, field.type_name());
                assert!(values.contains(&number), "{panel}: `{filter}`: {number} is not one of {values:?}");
            }
            rest = after;
        }
        let parts: Vec<&str> = rest.split('.').filter(|p| !p.is_empty()).collect();
        for (n, part) in parts.iter().enumerate() {
            let (name, index) = match part.split_once('[') {
                Some((name, index)) => (name, Some(index.trim_end_matches(']'))),
                None => (*part, None),
            };
            let field = message.field.iter().find(|f| f.name() == name);
            let field = field.unwrap_or_else(|| panic!("{panel}: `{path}`: {} has no field `{name}`", topic.name()));
            assert_eq!(index.is_some(), field.label() == Label::Repeated, "{panel}: `{path}`: `{name}` indexed or not");
            if let Some(index) = index {
                let _: usize = index.parse().unwrap();
            }
            if n + 1 < parts.len() {
                assert_eq!(field.r#type(), Type::Message, "{panel}: `{path}`: `{name}` has no fields");
                message = message_type(&descriptors, field.type_name());
            }
        }
    }
    // The views the issue asks for: trajectory, errors, slip, wheels, forces and margin,
    // supervisor, log, and the 3-D scene.
    for topic in
        ["/pose/reference", "/pose/estimate", "/pose/truth", "/tracking/error", "/slip", "/wheels", "/adhesion"]
    {
        assert!(topics_used.contains(topic), "no panel shows {topic}");
    }
    for topic in ["/adhesion/margin", "/controller/state", "/log"] {
        assert!(topics_used.contains(topic), "no panel shows {topic}");
    }
    assert!(paths.iter().any(|(_, p)| p == "/scene"), "the 3-D panel shows the scene");
}

/// The message type `full_name` (`.cmor.Slip`) of a descriptor set.
fn message_type<'a>(descriptors: &'a FileDescriptorSet, full_name: &str) -> &'a DescriptorProto {
    descriptors
        .file
        .iter()
        .flat_map(|file| file.message_type.iter().map(move |message| (file.package(), message)))
        .find(|(package, message)| format!(".{package}.{}", message.name()) == full_name)
        .map(|(_, message)| message)
        .unwrap_or_else(|| panic!("no message {full_name} in the schema"))
}

/// The numbers of the enum `full_name` (`.cmor.Wheel`).
fn enum_values(descriptors: &FileDescriptorSet, full_name: &str) -> Vec<i32> {
    descriptors
        .file
        .iter()
        .flat_map(|file| file.enum_type.iter().map(move |e| (file.package(), e)))
        .find(|(package, e)| format!(".{package}.{}", e.name()) == full_name)
        .map(|(_, e)| e.value.iter().map(|v| v.number()).collect())
        .unwrap_or_else(|| panic!("no enum {full_name} in the schema"))
}
