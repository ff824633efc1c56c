//! Compiles `proto/cmor.proto` into the recorder's message types and the FileDescriptorSet
//! each recording's schema records carry.

use std::path::PathBuf;

use protox::prost::Message as _;

fn main() {
    println!("cargo::rerun-if-changed=proto");
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    let descriptors = match protox::compile(["cmor.proto"], ["proto"]) {
        Ok(descriptors) => descriptors,
        Err(error) => panic!("proto/cmor.proto: {error}"),
    };
    // Each recording carries this set once per schema, twice over (data and summary): without
    // the source's comments and positions it is a quarter the size. The Rust keeps the comments.
    let mut carried = descriptors.clone();
    for file in &mut carried.file {
        file.source_code_info = None;
    }
    std::fs::write(out.join("cmor.fds"), carried.encode_to_vec()).expect("OUT_DIR is writable");
    prost_build::Config::new()
        .compile_fds(descriptors)
        .unwrap_or_else(|error| panic!("generating Rust from proto/cmor.proto: {error}"));
}
