//! Property test of the scene loader (issue 8): mutated seed scenes, random
//! key/value edits and garbage never make `kanegen` panic or hang; every
//! rejection is a one-line `error:` naming a place. The loader is reached
//! through `kanegen audit hdv --scene FILE`, which loads and validates the
//! scene without integrating it.

use proptest::prelude::*;
use std::process::Command;
use std::time::{Duration, Instant};

const SEED: &str = include_str!("../../examples/scenes/spin-up-ts15.toml");

fn run(text: &str, case: u64) -> (bool, String, Duration) {
    let dir = std::env::temp_dir().join(format!("kanegen-scene-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("case{case}.toml"));
    std::fs::write(&path, text).unwrap();
    let start = Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args([
            "audit",
            "hdv",
            "--format",
            "json",
            "--scene",
            path.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let took = start.elapsed();
    let _ = std::fs::remove_file(&path);
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        took,
    )
}

fn check(text: &str, case: u64) -> Result<(), TestCaseError> {
    let (ok, err, took) = run(text, case);
    prop_assert!(!err.contains("panicked"), "panic on:\n{text}\n{err}");
    prop_assert!(
        took < Duration::from_secs(20),
        "slow ({took:?}) on:\n{text}"
    );
    if !ok {
        let first = err.lines().next().unwrap_or("");
        prop_assert!(
            first.starts_with("error: "),
            "no one-line error on:\n{text}\n{err}"
        );
    }
    Ok(())
}

/// Values that stress the loader: wrong types, non-finite, extreme, empty.
fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-1.0".to_string()),
        Just("0".to_string()),
        Just("1e308".to_string()),
        Just("\"text\"".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        Just("{ kind = \"spin-up\" }".to_string()),
        Just("{ kind = \"table\", file = \"/nonexistent.csv\" }".to_string()),
        Just("{ kind = \"bogus\", value = 1 }".to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:e}")),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn edited_values_never_panic(line in 0usize..40, v in value(), case in any::<u64>()) {
        let mut lines: Vec<String> = SEED.lines().map(str::to_string).collect();
        let k = line % lines.len();
        if let Some((key, _)) = lines[k].clone().split_once('=') {
            lines[k] = format!("{key}= {v}");
        }
        check(&lines.join("\n"), case)?;
    }

    #[test]
    fn deleted_or_duplicated_lines_never_panic(line in 0usize..40, dup in any::<bool>(), case in any::<u64>()) {
        let mut lines: Vec<String> = SEED.lines().map(str::to_string).collect();
        let k = line % lines.len();
        if dup { let l = lines[k].clone(); lines.insert(k, l); } else { lines.remove(k); }
        check(&lines.join("\n"), case)?;
    }

    #[test]
    fn garbage_never_panics(text in "\\PC{0,300}", case in any::<u64>()) {
        check(&text, case)?;
    }
}
