//! Compiles the suite's own yardstick service (proto/bare.proto) with protox (pure Rust: no
//! system protoc) into OUT_DIR, with the codec of every `spade.v1` client and server, so that a
//! bare call is coded as a Plan is.

const PROTOS: [&str; 1] = ["bare.proto"];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    for proto in PROTOS {
        // tonic-prost-build 0.14 no longer emits these itself.
        println!("cargo:rerun-if-changed=proto/{proto}");
    }
    let descriptors = protox::compile(PROTOS, ["proto"])?;
    tonic_prost_build::configure()
        // The reply is prepared once and cloned per call: `Bytes` shares it, `Vec<u8>` copies.
        .bytes(".")
        .codec_path("spade_proto::codec::SpadeCodec")
        .build_client(true)
        .build_server(true)
        .compile_fds(descriptors)?;
    Ok(())
}
