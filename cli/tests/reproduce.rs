//! `kanegen reproduce`: the verdicts on CL match the seed paper's findings
//! (physics.md section 5) for every scene. The verdicts are computed by the
//! binary from its measurements; the expectations live only here.

use std::process::Command;

/// The paper's finding per scene (physics.md section 5): scene 1, both
/// spin-up variants, "CL fails"; 2 "agree"; 3 "clear qualitative
/// difference"; 4 "agree"; 5 "the error grows with the acceleration's size
/// but does not diverge".
const EXPECTED: [(&str, &str); 6] = [
    ("1a", "fails"),
    ("1b", "fails"),
    ("2", "reliable"),
    ("3", "fails"),
    ("4", "reliable"),
    ("5", "error grows with the acceleration"),
];

#[test]
fn verdicts_match_the_paper() {
    let out_dir = std::env::temp_dir().join(format!("kanegen-reproduce-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out_dir);
    let out = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args(["reproduce", "--quick", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report = std::fs::read_to_string(out_dir.join("report.md")).unwrap();
    for (scene, verdict) in EXPECTED {
        let row = report
            .lines()
            .find(|l| l.starts_with(&format!("| {scene} |")))
            .unwrap_or_else(|| panic!("no summary row for scene {scene}:\n{report}"));
        assert!(
            row.ends_with(&format!("| **{verdict}** |")),
            "scene {scene}: expected \"{verdict}\", row: {row}"
        );
    }
    // The stated criteria are in the report.
    assert!(report.contains("## How the verdict is computed"));
    // A CSV per scene and model, with the contract's header.
    for id in [
        "spin-up-ts240",
        "spin-up-ts15",
        "axial-rotation",
        "axial-acceleration",
        "lateral-translation",
        "axial-harmonic",
    ] {
        for model in ["cl", "hdv"] {
            let csv = std::fs::read_to_string(out_dir.join(format!("{id}-{model}.csv"))).unwrap();
            assert!(csv.starts_with("t,"), "{id}-{model}.csv");
        }
    }
    let _ = std::fs::remove_dir_all(&out_dir);
}
