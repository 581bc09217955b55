//! Compiles proto/spade/v1 with protox (pure Rust: no system protoc) and generates the tonic
//! services into OUT_DIR, with the encoded descriptor set for server reflection.

use std::path::PathBuf;

use prost::Message;

const PROTOS: [&str; 7] = [
    "spade/v1/types.proto",
    "spade/v1/scene_graph.proto",
    "spade/v1/planner.proto",
    "spade/v1/obstructions.proto",
    "spade/v1/tasks.proto",
    "spade/v1/store.proto",
    "google/rpc/status.proto",
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for proto in PROTOS {
        println!("cargo:rerun-if-changed={proto}");
    }
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    let descriptors = protox::compile(PROTOS, ["."])?;
    std::fs::write(
        out_dir.join("spade_descriptor.bin"),
        descriptors.encode_to_vec(),
    )?;
    tonic_prost_build::configure()
        // The CLI prints responses as JSON.
        .type_attribute(".spade.v1", "#[derive(serde::Serialize)]")
        // tonic-prost's codec, decoding each message from one slice (`codec.rs`).
        .codec_path("crate::codec::SpadeCodec")
        .build_client(true)
        .build_server(true)
        .compile_fds(descriptors)?;
    Ok(())
}
