//! `kanegen export state-space`: the command's files and errors (the
//! matrices themselves are checked in the engine's tests and by
//! python-control in `tests/clients/check_state_space.py`).

use std::path::{Path, PathBuf};
use std::process::Command;

fn kanegen(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args(args)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .output()
        .unwrap();
    (out.status.success(), String::from_utf8(out.stderr).unwrap())
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kanegen-export-ss-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

const SCENE: &str = "examples/scenes/spin-axial-constant.toml";

#[test]
fn writes_the_json() {
    let dir = scratch("ok");
    let out = dir.join("ss.json");
    let (ok, err) = kanegen(&["export", "state-space", SCENE, "-o", out.to_str().unwrap()]);
    assert!(ok, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["scene"], SCENE);
    assert_eq!(v["A"].as_array().unwrap().len(), 8);
    assert_eq!(entries(&dir), ["ss.json"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_unwritable_output_is_an_error_that_leaves_nothing() {
    let dir = scratch("unwritable");
    // A path under a regular file (fails even for root), and a path that is
    // an existing folder (the final rename fails after the text is written).
    std::fs::write(dir.join("file"), "keep").unwrap();
    std::fs::create_dir(dir.join("folder")).unwrap();
    for target in ["file/ss.json", "folder"] {
        let out = dir.join(target);
        let (ok, err) = kanegen(&["export", "state-space", SCENE, "-o", out.to_str().unwrap()]);
        assert!(!ok, "{target}");
        assert!(err.contains("cannot write"), "{err}");
        assert!(err.contains(out.to_str().unwrap()), "{err}");
        assert_eq!(
            entries(&dir),
            ["file", "folder"],
            "{target}: something was left"
        );
        assert!(entries(&dir.join("folder")).is_empty());
    }
    assert_eq!(std::fs::read_to_string(dir.join("file")).unwrap(), "keep");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_time_varying_scene_without_at_writes_nothing() {
    let dir = scratch("varying");
    let out = dir.join("ss.json");
    let out_s = out.to_str().unwrap();
    let base = [
        "export",
        "state-space",
        "examples/scenes/spin-up-ts15.toml",
        "-o",
        out_s,
    ];
    let (ok, err) = kanegen(&base);
    assert!(!ok);
    assert!(err.contains("`w3` varies in time (spin-up)"), "{err}");
    assert!(err.contains("--at TIME"), "{err}");
    assert!(entries(&dir).is_empty());
    let (ok, err) = kanegen(&[&base[..], &["--at", "7.5"]].concat());
    assert!(ok, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["at"], 7.5);
    let _ = std::fs::remove_dir_all(&dir);
}
