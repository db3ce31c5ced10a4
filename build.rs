//! gRPC code generation with the pure-Rust `protox` compiler, so a fresh clone needs no `protoc`.
use protox::prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let fds = protox::compile(
        ["motor_phm/v1/motor_phm.proto", "motor_phm/v1/systems.proto"],
        ["proto"],
    )?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    // `compile_fds` does not write the descriptor set itself; reflection needs it.
    std::fs::write(out.join("motor_phm_descriptor.bin"), fds.encode_to_vec())?;
    // One include file nests the packages as they are named, so that `motor_phm.systems.v1`
    // can use the messages of `motor_phm.v1` (src/grpc/mod.rs includes it).
    tonic_prost_build::configure()
        .include_file("motor_phm_protos.rs")
        .compile_fds(fds)?;
    println!("cargo:rerun-if-changed=proto");
    println!("cargo:rerun-if-changed=migrations");
    Ok(())
}
