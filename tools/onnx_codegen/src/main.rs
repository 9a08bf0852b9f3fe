//! Writes `src/export/onnx.rs`: the `prost` types of ONNX's `onnx.proto` (beside this
//! crate), compiled by `protox` (no `protoc` needed).

use std::path::Path;

fn main() {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = protox::compile(["onnx.proto"], [here]).expect("onnx.proto compiles");
    let out = here.join("../../src/export");
    prost_build::Config::new().out_dir(&out).compile_fds(files).expect("prost-build writes onnx.rs");
    println!("wrote {}", out.join("onnx.rs").display());
}
