//! Motion profiles: exact derivatives, spin-up continuity, spline exactness
//! and table errors.

use approx::assert_abs_diff_eq;
use kanegen_runtime::motion::MotionSource;
use kanegen_runtime::profile::{Motion, Profile, TableError, TableProfile};

fn cubic(t: f64) -> f64 {
    1.0 - 2.0 * t + 0.5 * t * t + 0.25 * t * t * t
}

fn cubic_table() -> TableProfile {
    let mut text = String::from("time,value\n");
    for t in [0.0, 0.3, 1.0, 1.2, 2.0, 3.5, 4.0] {
        text.push_str(&format!("{t},{}\n", cubic(t)));
    }
    TableProfile::from_csv_str(&text).unwrap()
}

fn all_kinds() -> Vec<Profile> {
    vec![
        Profile::Zero,
        Profile::Constant { value: 2.5 },
        Profile::Ramp {
            rate: 25.0,
            initial: 1.0,
        },
        Profile::SpinUp {
            final_value: 6.0,
            ramp_time: 15.0,
        },
        Profile::OneMinusCos {
            amplitude: 10.0,
            frequency: 1.0,
        },
        Profile::Sine {
            amplitude: 2.0,
            frequency: 3.0,
            phase: 0.4,
        },
        Profile::Table(cubic_table()),
    ]
}

#[test]
fn rates_match_central_differences() {
    let h = 1e-6;
    for p in all_kinds() {
        for t in [0.1, 0.77, 1.1, 2.9, 3.9] {
            let fd = (p.value(t + h) - p.value(t - h)) / (2.0 * h);
            // Central difference error ~ h^2 |f'''| + roundoff 1e-16 |f| / h: 1e-6.
            assert_abs_diff_eq!(p.rate(t), fd, epsilon = 1e-6);
        }
    }
}

#[test]
fn spin_up_is_continuous_at_ts() {
    let p = Profile::SpinUp {
        final_value: 6.0,
        ramp_time: 240.0,
    };
    let e = 1e-9;
    assert_abs_diff_eq!(p.value(240.0 - e), 6.0, epsilon = 1e-9);
    assert_abs_diff_eq!(p.value(240.0 + e), 6.0, epsilon = 1e-15);
    assert_abs_diff_eq!(p.rate(240.0 - e), 0.0, epsilon = 1e-12);
    assert_eq!(p.rate(240.0 + e), 0.0);
    assert_eq!(p.value(0.0), 0.0);
    assert_abs_diff_eq!(p.rate(120.0), 2.0 * 6.0 / 240.0, epsilon = 1e-15);
    assert!(!p.is_constant());
}

#[test]
fn not_a_knot_spline_reproduces_a_cubic() {
    let tab = cubic_table();
    for i in 0..=400 {
        let t = 4.0 * i as f64 / 400.0;
        // Exact up to rounding of the tridiagonal solve.
        assert_abs_diff_eq!(tab.value(t), cubic(t), epsilon = 1e-12);
        let d = -2.0 + t + 0.75 * t * t;
        assert_abs_diff_eq!(tab.rate(t), d, epsilon = 1e-11);
    }
    assert!(tab.covers(0.0, 4.0).is_ok());
    let e = tab.covers(0.0, 5.0).unwrap_err();
    assert!(matches!(e, TableError::NotCovered { .. }));
    assert!(e.to_string().contains("[0, 5]"), "{e}");
}

#[test]
fn bad_tables_are_errors_naming_the_line() {
    let e = TableProfile::from_csv_str("t,v\n0,1\n1,2\n1,3\n2,4\n").unwrap_err();
    assert!(matches!(e, TableError::NonMonotonic { line: 4, .. }), "{e}");
    let e = TableProfile::from_csv_str("0,1\n1,NaN\n2,2\n3,3\n").unwrap_err();
    assert!(matches!(e, TableError::NonFinite { line: 2 }), "{e}");
    let e = TableProfile::from_csv_str("0,1\n1,2\n2,3\n").unwrap_err();
    assert!(
        matches!(e, TableError::TooFewRows { found: 3, min: 4 }),
        "{e}"
    );
    let e = TableProfile::from_csv_str("0,1\n1,x\n2,2\n3,3\n").unwrap_err();
    assert!(
        matches!(
            e,
            TableError::Unparseable {
                line: 2,
                column: 2,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("line 2"));
    let e = TableProfile::from_csv_str("0,1\n1,2,3\n").unwrap_err();
    assert!(matches!(e, TableError::ColumnCount { line: 2, found: 3 }));
    let e = TableProfile::from_csv_file("/nonexistent/table.csv").unwrap_err();
    assert!(matches!(e, TableError::Io { .. }));
}

#[test]
fn motion_source_and_time_invariance() {
    let signals: Vec<String> = ["w1", "w2", "w3", "v1", "v2", "v3"]
        .map(String::from)
        .to_vec();
    let m = Motion::at_rest().with("w1", Profile::constant(3.0));
    assert!(m.is_time_invariant());
    let mut values = [[0.0; 2]; 6];
    let bound = m.bind(&signals).unwrap();
    assert!(bound.is_time_invariant());
    bound.fill(1.0, &mut values);
    assert_eq!(values[0], [3.0, 0.0]);
    assert_eq!(values[1..], [[0.0; 2]; 5]);
    let m = m.with("v1", Profile::one_minus_cos(10.0, 1.0));
    assert!(!m.is_time_invariant());
    assert_eq!(m.names().collect::<Vec<_>>(), ["v1", "w1"]);
    assert_eq!(m.get("v1"), Some(&Profile::one_minus_cos(10.0, 1.0)));
    assert_eq!(m.get("v2"), None);
    m.bind(&signals).unwrap().fill(0.5, &mut values);
    assert_abs_diff_eq!(values[3][0], 10.0 * (1.0 - 0.5f64.cos()), epsilon = 1e-15);
    assert_abs_diff_eq!(values[3][1], 10.0 * 0.5f64.sin(), epsilon = 1e-15);
    // Bound to another order (a model with other or fewer signals).
    let other: Vec<String> = ["v1", "w1"].map(String::from).to_vec();
    let mut two = [[0.0; 2]; 2];
    m.bind(&other).unwrap().fill(0.5, &mut two);
    assert_eq!(two[1], [3.0, 0.0]);
    assert_abs_diff_eq!(two[0][0], values[3][0], epsilon = 0.0);
    // A signal the model lacks is an error naming it and the model's signals.
    let e = m.bind(&["w1", "w2", "w3"]).unwrap_err();
    assert_eq!(e.signal, "v1");
    assert_eq!(
        e.to_string(),
        "unknown motion signal `v1` (the model's signals: w1, w2, w3)"
    );
    let mut m = Motion::at_rest();
    assert_eq!(m.set("w3", Profile::spin_up(6.0, 15.0)), None);
    assert_eq!(
        m.set("w3", Profile::ramp(1.0)),
        Some(Profile::SpinUp {
            final_value: 6.0,
            ramp_time: 15.0
        })
    );
    assert!(Profile::Zero.is_zero() && Profile::ramp(0.0).is_zero());
    assert!(!Profile::ramp(25.0).is_constant());
}
