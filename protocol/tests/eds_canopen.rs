//! The generated EDS files, loaded by the Python `canopen` package (`pip install canopen`),
//! describe the same objects, types, access and (for node 3) values as our dictionaries. CI
//! installs canopen and sets CMOR_REQUIRE_TOOLS=1.

use std::process::Command;

use cmor_protocol::dictionary::Object;
use cmor_protocol::drive_dictionary::drive_objects;
use cmor_protocol::drive_profile::DriveProfile;
use cmor_protocol::sensor_dictionary::{
    DEFAULT_FORCE_SYNCS_PER_SAMPLE, force_sensor_objects, gyro_objects, pose_source_objects,
};

fn eds_files() -> Vec<(String, Vec<Object>)> {
    let docs = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/");
    let mut files: Vec<_> = DriveProfile::ALL
        .into_iter()
        .map(|profile| (format!("{docs}{}", profile.facts().eds_file), drive_objects(profile)))
        .collect();
    files.extend([
        (format!("{docs}cmor-force-sensor.eds"), force_sensor_objects(DEFAULT_FORCE_SYNCS_PER_SAMPLE)),
        (format!("{docs}cmor-pose-source.eds"), pose_source_objects()),
        (format!("{docs}cmor-gyro.eds"), gyro_objects()),
    ]);
    files
}

const DUMP: &str = r#"
import json, sys, canopen
od = canopen.import_od(sys.argv[1], node_id=3)
out = []
for obj in od.values():
    entries = [obj] if isinstance(obj, canopen.objectdictionary.ODVariable) else list(obj.values())
    for v in entries:
        out.append({"index": v.index, "sub": v.subindex, "type": v.data_type, "access": v.access_type,
                    "mappable": v.pdo_mappable, "default": v.default})
print(json.dumps(out))
"#;

#[test]
fn canopen_loads_every_eds_as_our_dictionary() {
    let has_canopen = Command::new("python3").args(["-c", "import canopen"]).status().is_ok_and(|s| s.success());
    if !has_canopen {
        assert!(std::env::var_os("CMOR_REQUIRE_TOOLS").is_none(), "python3 with canopen is required but missing");
        eprintln!("skipped: python3 -m pip install canopen (.ci/run installs it)");
        return;
    }
    for (eds, objects) in eds_files() {
        let output = Command::new("python3").args(["-c", DUMP, &eds]).output().expect("python3 runs");
        assert!(output.status.success(), "{eds}: {}", String::from_utf8_lossy(&output.stderr));
        let loaded: Vec<serde_json::Value> = serde_json::from_slice(&output.stdout).expect("the dump is JSON");
        let ours: Vec<_> = objects.into_iter().flat_map(|o| o.entries).collect();
        assert_eq!(loaded.len(), ours.len(), "{eds}: {loaded:?}");
        for entry in ours {
            let what = format!("{eds} {:04X}sub{} {}", entry.index, entry.sub, entry.name);
            let found = loaded
                .iter()
                .find(|v| v["index"] == entry.index && v["sub"] == entry.sub)
                .unwrap_or_else(|| panic!("{what} not loaded"));
            assert_eq!(found["type"], entry.data_type.code(), "{what}");
            assert_eq!(found["access"], entry.access.eds_name(), "{what}");
            assert_eq!(found["mappable"], entry.pdo_mappable, "{what}");
            if let Some(value) = entry.default.for_node(3) {
                // canopen reads signed types as signed; every constant here is non-negative.
                assert_eq!(found["default"], value, "{what}");
            }
            if let cmor_protocol::dictionary::DefaultValue::Text(text) = entry.default {
                assert_eq!(found["default"], text, "{what}");
            }
        }
    }
}
