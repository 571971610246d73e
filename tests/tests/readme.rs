//! The README's `build.rs` quickstart is the example crate's build script,
//! which the workspace compiles: if one changes, this test makes the other
//! follow.

#[test]
fn readme_quickstart_is_the_example_build_script() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let readme = std::fs::read_to_string(format!("{root}/README.md")).unwrap();
    let build = std::fs::read_to_string(format!("{root}/examples/turbine-blade/build.rs")).unwrap();
    assert!(
        readme.contains(&build),
        "README.md must quote examples/turbine-blade/build.rs verbatim"
    );
}

#[test]
fn readme_library_example_is_the_engine_example() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let readme = std::fs::read_to_string(format!("{root}/README.md")).unwrap();
    let example = std::fs::read_to_string(format!("{root}/engine/examples/run_scene.rs")).unwrap();
    assert!(
        readme.contains(&example),
        "README.md must quote engine/examples/run_scene.rs verbatim"
    );
}
