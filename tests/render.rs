//! The renderer seen from outside the crate. To look at frames, `labrun render` writes them.
#![cfg(feature = "sim-server")] // needs the whole runtime: the default features

use labrun::machine::{builtin, load_machine, Machine};
use labrun::sim::render::{set_scene, write_set, Conditions};

fn benchtop() -> Machine {
    load_machine(builtin("benchtop").unwrap()).unwrap()
}

#[test]
fn a_set_regenerates_frame_by_frame() {
    let m = benchtop();
    let dir = std::env::temp_dir().join(format!("labrun-render-set-{}", std::process::id()));
    write_set(&m, 99, 1, &dir, Conditions::Clean).unwrap();
    let text = std::fs::read_to_string(dir.join("frame_0000.json")).unwrap();
    let truth: labrun::sim::render::Truth = serde_json::from_str(&text).unwrap();
    assert_eq!(truth.scene, set_scene(&m, 99, 0, Conditions::Clean));
    std::fs::remove_dir_all(&dir).unwrap();
}
