//! Generates the stirl.v1 Rust code at build time.
//!
//! Why build.rs rather than checked-in code: the generated files are large and
//! change with every prost/tonic bump, and a vendored `protoc` makes the build
//! hermetic. The `rerun-if-changed` lines are explicit rather than left to the
//! builder, so what triggers a rebuild is visible here.

const PROTOS: &[&str] = &["stirl/v1/jobs.proto", "stirl/v1/worker.proto"];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // prost-build runs the `protoc` named by PROTOC; the vendored one needs no install.
    std::env::set_var("PROTOC", protoc_bin_vendored::protoc_bin_path()?);
    println!("cargo:rerun-if-changed=build.rs");
    for proto in PROTOS {
        println!("cargo:rerun-if-changed={proto}");
    }
    let out_dir = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    tonic_prost_build::configure()
        .emit_rerun_if_changed(false)
        .file_descriptor_set_path(out_dir.join("stirl_descriptor.bin"))
        // Job specs are parsed from TOML straight into the proto types, so the
        // TOML files map one-to-one onto JobSpec and unknown keys are refused.
        .message_attribute(".stirl.v1.JobSpec", SERDE)
        .message_attribute(".stirl.v1.SacSpec", SERDE)
        .message_attribute(".stirl.v1.RolloutSpec", SERDE)
        .message_attribute(".stirl.v1.EvalSpec", SERDE)
        .message_attribute(".stirl.v1.LearnerSpec", SERDE)
        .message_attribute(".stirl.v1.IrlSpec", SERDE)
        .message_attribute(".stirl.v1.CriticSpec", SERDE)
        .message_attribute(".stirl.v1.RewardSpec", SERDE)
        .message_attribute(".stirl.v1.CollectSpec", SERDE)
        .compile_protos(PROTOS, &["."])?;
    Ok(())
}

const SERDE: &str = "#[derive(serde::Serialize, serde::Deserialize)] #[serde(deny_unknown_fields, default)]";
