//! With the `sila` feature, compiles the SiLA 2 protobuf in `src/sila/proto` (the framework's
//! messages, written from the standard, and each feature's, made from its Feature Definition
//! by `scripts/fdl2proto.py`) into Rust with tonic-build. It needs `protoc` (Debian's
//! protobuf-compiler, which `scripts/setup.sh` installs).

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    #[cfg(feature = "sila")]
    sila();
}

#[cfg(feature = "sila")]
fn sila() {
    let dir = std::path::Path::new("src/sila/proto");
    println!("cargo:rerun-if-changed={}", dir.display());
    let mut protos: Vec<_> = std::fs::read_dir(dir)
        .expect("src/sila/proto is part of the source tree")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "proto"))
        .collect();
    protos.sort();
    for p in &protos {
        println!("cargo:rerun-if-changed={}", p.display());
    }
    if let Err(e) = tonic_build::configure()
        .build_client(false)
        .compile_protos(&protos, &[dir])
    {
        // protoc is the usual cause: say so rather than panic with a backtrace.
        eprintln!("labrun build: compiling the SiLA 2 protobuf failed: {e}");
        eprintln!("labrun build: it needs protoc (apt-get install protobuf-compiler, or run scripts/setup.sh)");
        std::process::exit(1);
    }
}
