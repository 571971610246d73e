//! `kanegen validity-map` and `kanegen merge`: CSV layout, resume, shards,
//! bad arguments.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kanegen-vmap-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn kanegen(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kanegen"))
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A cheap spin-up: one bending mode, no axial mode, 2 s.
const SCENE: &str = r#"model = "hdv"
[beam]
length = 10.0
mass_per_length = 1.2
ea = 2.8e7
ei_zz = 1.4e4
ei_yy = 1.4e4
[modes]
axial = 0
u2 = 1
u3 = 0
[motion]
w3 = { kind = "spin-up", final = 6.0, ramp_time = 15.0 }
[solve]
t_end = 2.0
method = "dopri5"
rtol = 1e-6
atol = 1e-9
output_every = 0.1
outputs = ["tip_u2"]
"#;

const VARY: [&str; 4] = [
    "--vary",
    "motion.w3.final=2:8:2",
    "--vary",
    "motion.w3.ramp_time=1:4:2",
];

fn setup(name: &str) -> PathBuf {
    let d = dir(name);
    std::fs::write(d.join("scene.toml"), SCENE).unwrap();
    d
}

fn run_map(d: &Path, out: &str, extra: &[&str]) -> Output {
    let mut args = vec!["validity-map", "scene.toml"];
    args.extend(VARY);
    args.extend(["--out", out, "--jobs", "2"]);
    args.extend(extra);
    let o = kanegen(&args, d);
    assert!(o.status.success(), "validity-map failed: {}", stderr(&o));
    o
}

/// Data rows sorted by grid index, without the run-time column.
fn rows(path: &Path) -> (String, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().to_string();
    let rt = header.split(',').position(|c| c == "run_time_s").unwrap();
    let mut rows: Vec<Vec<String>> = lines
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(k, _)| *k != rt)
                .map(|(_, c)| c.to_string())
                .collect()
        })
        .collect();
    rows.sort_by_key(|r| {
        (
            r[0].parse::<usize>().unwrap(),
            r[1].parse::<usize>().unwrap(),
        )
    });
    (header, rows)
}

const HEADER: &str = "i,j,motion.w3.final,motion.w3.ramp_time,peak-relative-difference,cl_diverged,cl_divergence_time,hdv_diverged,hdv_peak,cl_peak,pred_geometric_ratio,pred_cl_stiffness_min,pred_critical_speed,pred_peak_spin,pred_buckling_accel,pred_peak_accel,status,run_time_s,grid";

#[test]
fn a_2x2_sweep_writes_csv_map_and_summary_and_resumes() {
    let d = setup("basic");
    run_map(&d, "out", &[]);
    let csv = d.join("out/map.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], HEADER);
    assert_eq!(lines.len(), 5, "{text}");
    let (_, r) = rows(&csv);
    let idx: Vec<(String, String)> = r.iter().map(|r| (r[0].clone(), r[1].clone())).collect();
    assert_eq!(
        idx,
        [("0", "0"), ("0", "1"), ("1", "0"), ("1", "1")].map(|(a, b)| (a.into(), b.into()))
    );
    // Values of the grid: final 2 or 8, ramp_time 1 or 4.
    assert_eq!((r[3][2].as_str(), r[3][3].as_str()), ("8", "4"));
    for f in ["map.png", "map.svg", "summary.md"] {
        assert!(d.join("out").join(f).is_file(), "{f} missing");
    }
    let summary = std::fs::read_to_string(d.join("out/summary.md")).unwrap();
    assert!(summary.contains("points: 4 of 4 measured"), "{summary}");
    assert!(summary.contains("agree at"), "{summary}");

    // Without --resume, an existing CSV is refused.
    let mut args = vec!["validity-map", "scene.toml"];
    args.extend(VARY);
    args.extend(["--out", "out"]);
    let o = kanegen(&args, &d);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("pass --resume"), "{}", stderr(&o));

    // Delete one row; --resume recomputes that point only and keeps the others.
    let kept: Vec<&str> = lines
        .iter()
        .copied()
        .filter(|l| !l.starts_with("1,0,"))
        .collect();
    assert_eq!(kept.len(), 4);
    std::fs::write(&csv, format!("{}\n", kept.join("\n"))).unwrap();
    let o = run_map(&d, "out", &["--resume"]);
    let err = stderr(&o);
    assert!(
        err.contains("3 already in") && err.contains("1 to run"),
        "{err}"
    );
    let text2 = std::fs::read_to_string(&csv).unwrap();
    let lines2: Vec<&str> = text2.lines().collect();
    assert_eq!(lines2.len(), 5);
    assert_eq!(&lines2[..4], &kept[..], "finished points kept as they were");
    assert!(lines2[4].starts_with("1,0,"));
    assert_eq!(rows(&csv), (rows(&csv).0, r.clone()));

    // A torn last line (an interrupted write) is dropped and recomputed.
    let torn = format!("{}\n{}", kept.join("\n"), &lines[3][..10]);
    std::fs::write(&csv, torn).unwrap();
    let o = run_map(&d, "out", &["--resume"]);
    assert!(stderr(&o).contains("torn"), "{}", stderr(&o));
    assert_eq!(rows(&csv).1, r);

    // Resuming with another range is refused.
    let o = kanegen(
        &[
            "validity-map",
            "scene.toml",
            "--vary",
            "motion.w3.final=2:9:2",
            "--vary",
            "motion.w3.ramp_time=1:4:2",
            "--out",
            "out",
            "--resume",
        ],
        &d,
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("another START:STOP:COUNT"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn two_shards_merged_equal_the_unsharded_run() {
    let d = setup("shards");
    run_map(&d, "full", &[]);
    run_map(&d, "sh", &["--shard", "1/2"]);
    run_map(&d, "sh", &["--shard", "2/2"]);
    let (h1, r1) = rows(&d.join("sh/shard-1-of-2.csv"));
    assert_eq!(h1, HEADER);
    // Point p = i * 2 + j; shard 1 has the even points.
    let idx: Vec<(String, String)> = r1.iter().map(|r| (r[0].clone(), r[1].clone())).collect();
    assert_eq!(
        idx,
        [("0", "0"), ("1", "0")].map(|(a, b)| (a.into(), b.into()))
    );
    assert!(!d.join("sh/map.png").exists(), "a shard draws no map");
    let o = kanegen(
        &[
            "merge",
            "sh/shard-2-of-2.csv",
            "sh/shard-1-of-2.csv",
            "sh/shard-1-of-2.csv",
            "-o",
            "merged.csv",
            "--plot",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("2 duplicates dropped"),
        "{}",
        stderr(&o)
    );
    assert_eq!(rows(&d.join("merged.csv")), rows(&d.join("full/map.csv")));
    // Sorted by grid index.
    let merged = std::fs::read_to_string(d.join("merged.csv")).unwrap();
    let firsts: Vec<&str> = merged.lines().skip(1).map(|l| &l[..3]).collect();
    assert_eq!(firsts, ["0,0", "0,1", "1,0", "1,1"]);
    for f in ["merged.png", "merged.svg", "merged.summary.md"] {
        assert!(d.join(f).is_file(), "{f} missing");
    }

    // One shard alone: the missing points are named.
    let o = kanegen(&["merge", "sh/shard-1-of-2.csv", "-o", "half.csv"], &d);
    assert!(o.status.success());
    assert!(
        stderr(&o).contains("2 of 4 points missing: (i=0, j=1), (i=1, j=1)"),
        "{}",
        stderr(&o)
    );

    // Headers that differ are refused.
    std::fs::write(d.join("other.csv"), "i,x,peak-relative-difference\n").unwrap();
    let o = kanegen(
        &["merge", "sh/shard-1-of-2.csv", "other.csv", "-o", "m.csv"],
        &d,
    );
    assert!(!o.status.success());
}

#[test]
fn a_1d_sweep_writes_a_line_plot() {
    let d = setup("line");
    let o = kanegen(
        &[
            "validity-map",
            "scene.toml",
            "--vary",
            "motion.w3.final=1:3:3",
            "--metric",
            "max-abs-difference",
            "--tolerance",
            "0.01",
            "--out",
            "out",
        ],
        &d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(d.join("out/map.csv")).unwrap();
    assert!(
        text.starts_with("i,motion.w3.final,max-abs-difference,cl_diverged,"),
        "{text}"
    );
    assert_eq!(text.lines().count(), 4);
    assert!(d.join("out/map.png").is_file() && d.join("out/map.svg").is_file());
}

#[test]
fn bad_arguments_give_one_line_errors() {
    let d = setup("bad");
    std::fs::write(d.join("file"), "").unwrap();
    let cases: [(&[&str], &str); 9] = [
        (
            &["--vary", "motion.w3.finale=1:2:2"],
            "error: --vary: unknown scene key `motion.w3.finale` (did you mean `motion.w3.final`?)",
        ),
        (
            &["--vary", "beam.lenght=1:2:2"],
            "error: --vary: unknown scene key `beam.lenght` (did you mean `beam.length`?)",
        ),
        (
            &["--vary", "motion.w3.final=1:2:0"],
            "error: --vary motion.w3.final=1:2:0: COUNT must be at least 1, got 0",
        ),
        (
            &["--vary", "motion.w3.final=nan:2:2"],
            "error: --vary motion.w3.final=nan:2:2: START must be a finite number, got NaN",
        ),
        (
            &["--vary", "motion.w3.final=1:inf:2"],
            "error: --vary motion.w3.final=1:inf:2: STOP must be a finite number, got inf",
        ),
        (
            &["--vary", "motion.w3.final=1:2:2", "--shard", "3/2"],
            "error: --shard 3/2: K must be between 1 and N = 2",
        ),
        (
            &["--vary", "motion.w3.final=1:2:2", "--shard", "0/2"],
            "error: --shard 0/2: K must be between 1 and N = 2",
        ),
        (
            &["--vary", "motion.w3.amplitude=1:2:2"],
            "error: --vary: scene.toml [motion.w3.amplitude=1]: `motion.w3.amplitude`: not a parameter of kind \"spin-up\" (it takes final, ramp_time)",
        ),
        (
            &["--vary", "motion.w3.final=1:2:2", "--out", "file/sub"],
            "error: --out file/sub: cannot create the folder:",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec!["validity-map", "scene.toml"];
        args.extend(extra);
        let o = kanegen(&args, &d);
        let err = stderr(&o);
        assert!(!o.status.success(), "{extra:?} accepted");
        assert!(!err.contains("panicked"), "{extra:?} panicked: {err}");
        let first = err.lines().next().unwrap_or_default();
        assert!(
            first.starts_with(want),
            "{extra:?}:\n got  {first}\n want {want}"
        );
    }
}
