//! For each seed scene, under both models: the specialized kernel's wanted
//! outputs equal the unspecialized (full) kernel's to round-off over a short
//! integration (fixed-step RK4, 1 s, from the scene's initial condition),
//! and the specialization removed what the paper's scenes do not need.

use kanegen_runtime::motion::MotionSource;
use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use kanegen_tests::harness::{self, rk4, state_map};
use kanegen_tests::{cl, hdv};
use nalgebra::{Const, SVector};

/// Initial state: at rest, or (if `u2` starts nonzero) the first `u2` mode
/// scaled so that `tip_u2 = 0.1`.
fn initial<K, const N: usize>(k: &K, coords: &[(&str, usize, usize)], tip: bool) -> SVector<f64, N>
where
    K: Outputs<OutDim = Const<N>>,
{
    let mut y = SVector::<f64, N>::zeros();
    if tip {
        let (_, off, _) = coords.iter().find(|c| c.0 == "u2").expect("u2 kept");
        y[*off] = 1.0;
        let mut out = vec![0.0; k.output_names().len()];
        k.outputs_inplace(&y, &mut out);
        let i = k
            .output_names()
            .iter()
            .position(|n| *n == "tip_u2")
            .expect("tip_u2");
        y[*off] = 0.1 / out[i];
    }
    y
}

/// Integrate both and return the worst relative difference of every wanted
/// output of the specialized kernel (relative to the output's largest value).
#[allow(clippy::too_many_arguments)]
fn compare<S, F, const NS: usize, const NF: usize>(
    label: &str,
    spec: &S,
    spec_coords: &[(&'static str, usize, usize)],
    full: &F,
    full_coords: &[(&'static str, usize, usize)],
    tip: bool,
) -> f64
where
    S: FirstOrderSystem<Dim = Const<NS>> + Outputs<OutDim = Const<NS>>,
    F: FirstOrderSystem<Dim = Const<NF>> + Outputs<OutDim = Const<NF>>,
{
    let ys = initial(spec, spec_coords, tip);
    // The same initial state in the full kernel's coordinates.
    let map = state_map(spec_coords, full_coords);
    let mut yf = SVector::<f64, NF>::zeros();
    for (i, &j) in map.iter().enumerate() {
        yf[j] = ys[i];
    }
    let (h, steps) = (1e-4, 10_000);
    let names = spec.output_names().to_vec();
    let mut a = vec![vec![0.0; names.len()]; steps];
    let mut step = 0;
    rk4(spec, &ys, h, steps, |_, y| {
        spec.outputs_inplace(y, &mut a[step]);
        step += 1;
    });
    let fnames = full.output_names().to_vec();
    let idx: Vec<usize> = names
        .iter()
        .map(|n| {
            fnames
                .iter()
                .position(|f| f == n)
                .expect("output in full kernel")
        })
        .collect();
    let mut b = vec![vec![0.0; names.len()]; steps];
    let mut step = 0;
    let mut buf = vec![0.0; fnames.len()];
    rk4(full, &yf, h, steps, |_, y| {
        full.outputs_inplace(y, &mut buf);
        for (k, &i) in idx.iter().enumerate() {
            b[step][k] = buf[i];
        }
        step += 1;
    });
    let mut worst = 0.0f64;
    for (k, name) in names.iter().enumerate() {
        let scale = b.iter().map(|r| r[k].abs()).fold(0.0, f64::max);
        let diff = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x[k] - y[k]).abs())
            .fold(0.0, f64::max);
        let r = if scale == 0.0 { diff } else { diff / scale };
        eprintln!(
            "{label}: {name}: max |output| {scale:.3e}, worst relative difference {r:.1e} (N = {NS} vs {NF})"
        );
        worst = worst.max(r);
    }
    worst
}

const TOL: f64 = 1e-10;

type Motion = kanegen_tests::harness::MotionFn;

fn fields<M: MotionSource>(c: &[(&'static str, usize, usize)]) -> Vec<&'static str> {
    let _ = std::marker::PhantomData::<M>;
    c.iter().map(|c| c.0).collect()
}

macro_rules! scene_test {
    ($name:ident, $model:ident, $full:ident, $spec:ident, $motion:ident, $tip:expr, $kept:expr) => {
        #[test]
        fn $name() {
            let motion: Motion = harness::$motion;
            let s = $model::$spec::new(motion);
            let f = $model::$full::new(motion);
            assert_eq!(
                fields::<Motion>(&$model::$spec::<Motion>::COORDINATES),
                $kept,
                "kept fields"
            );
            let w = compare(
                stringify!($name),
                &s,
                &$model::$spec::<Motion>::COORDINATES,
                &f,
                &$model::$full::<Motion>::COORDINATES,
                $tip,
            );
            assert!(w <= TOL, "{}: outputs differ by {w:e}", stringify!($name));
        }
    };
}

// The paper's claims, under CL: spin-up needs no u3; axial rotation needs no
// axial coordinates; lateral translation needs only u2.
scene_test!(
    cl_spin_up,
    cl,
    ClFull,
    ClSpinUp,
    spin_up,
    false,
    ["u1", "u2"]
);
scene_test!(
    cl_axial_rotation,
    cl,
    ClFull,
    ClAxialRotation,
    axial_rotation,
    true,
    ["u2", "u3"]
);
scene_test!(
    cl_axial_acceleration,
    cl,
    ClFull,
    ClAxialAcceleration,
    axial_acceleration,
    true,
    ["u1", "u2"]
);
scene_test!(
    cl_lateral_translation,
    cl,
    ClFull,
    ClLateralTranslation,
    lateral_translation,
    false,
    ["u2"]
);
scene_test!(
    cl_axial_translation,
    cl,
    ClFull,
    ClAxialTranslation,
    axial_translation,
    true,
    ["u1", "u2"]
);
// ... and under HDV.
scene_test!(
    hdv_spin_up,
    hdv,
    HdvFull,
    HdvSpinUp,
    spin_up,
    false,
    ["s", "u2"]
);
scene_test!(
    hdv_axial_rotation,
    hdv,
    HdvFull,
    HdvAxialRotation,
    axial_rotation,
    true,
    ["u2", "u3"]
);
scene_test!(
    hdv_axial_acceleration,
    hdv,
    HdvFull,
    HdvAxialAcceleration,
    axial_acceleration,
    true,
    ["s", "u2"]
);
scene_test!(
    hdv_lateral_translation,
    hdv,
    HdvFull,
    HdvLateralTranslation,
    lateral_translation,
    false,
    ["u2"]
);
scene_test!(
    hdv_axial_translation,
    hdv,
    HdvFull,
    HdvAxialTranslation,
    axial_translation,
    true,
    ["s", "u2"]
);
