//! Every generated kernel against the generic (dynamic-size) path: the
//! right-hand side, the Jacobian, the outputs and the physical matrices at
//! random states and times, to 1e-12 relative.

use kanegen_runtime::generic::GenericSystem;
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::motion::MotionSource;
use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use kanegen_tests::harness::{self, Rng, generic, modes3, rel, state_map};
use kanegen_tests::{cl, cl_params, cl_runtime, hdv, hdv_params, hdv_runtime};
use nalgebra::{DMatrix, DVector, OMatrix, OVector, U1};
use std::sync::OnceLock;

fn derived(model: &str) -> &'static DerivedSystem {
    static CL: OnceLock<DerivedSystem> = OnceLock::new();
    static HDV: OnceLock<DerivedSystem> = OnceLock::new();
    let cell = if model == "cl" { &CL } else { &HDV };
    cell.get_or_init(|| kanegen::derive_model(model).expect("derive").system)
}

const TOL: f64 = 1e-12;

/// Row-wise relative difference of `a` (kernel, small) and the `rows x cols`
/// restriction of `b` (generic) through `rmap`, `cmap`.
fn rel_rows(a: &[Vec<f64>], b: &DMatrix<f64>, rmap: &[usize], cmap: &[usize]) -> f64 {
    let mut worst = 0.0f64;
    for (i, row) in a.iter().enumerate() {
        let brow: Vec<f64> = cmap.iter().map(|&j| b[(rmap[i], j)]).collect();
        // The whole generic row sets the scale (entries outside the kernel's
        // coordinates multiply coordinates the kernel does not carry).
        let scale = (0..b.ncols())
            .map(|j| b[(rmap[i], j)].abs())
            .fold(1e-300, f64::max);
        let d = row
            .iter()
            .zip(&brow)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        worst = worst.max(d / scale);
    }
    worst
}

/// What the inherent methods of a generated kernel give, for comparison.
struct Physical {
    mass: Vec<Vec<f64>>,
    stiffness: Vec<Vec<f64>>,
    gyroscopic: Vec<Vec<f64>>,
    forcing: Vec<f64>,
}

fn rows_of<R: nalgebra::Dim, C: nalgebra::Dim, S: nalgebra::RawStorage<f64, R, C>>(
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

fn check<K, M>(
    label: &str,
    kernel: &K,
    coords: &[(&'static str, usize, usize)],
    reference: &GenericSystem<M>,
    physical: &dyn Fn(f64) -> Physical,
    expect_time_invariant: bool,
) where
    M: MotionSource,
    K: FirstOrderSystem + Outputs<OutDim = <K as FirstOrderSystem>::Dim>,
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim>
        + nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim, <K as FirstOrderSystem>::Dim>,
{
    let full: Vec<(&str, usize, usize)> = reference
        .coordinate_layout()
        .iter()
        .map(|b| (b.field.as_str(), b.offset, b.count))
        .collect();
    let map = state_map(coords, &full);
    let n = map.len() / 2;
    let nf = reference.coordinate_count();
    assert_eq!(
        kernel.is_time_invariant(),
        expect_time_invariant,
        "{label}: time invariance"
    );
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ label.len() as u64);
    let (mut w_rhs, mut w_out, mut w_jac, mut w_phys) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for _ in 0..16 {
        let t = 10.0 * (rng.uniform() + 1.0);
        let mut y: OVector<f64, K::Dim> = OVector::zeros_generic(kernel.dim(), U1);
        for i in 0..2 * n {
            y[i] = if i < n { 0.01 } else { 0.1 } * rng.uniform();
        }
        let mut yg = DVector::zeros(2 * nf);
        for i in 0..2 * n {
            yg[map[i]] = y[i];
        }
        // Right-hand side, block by block (each field's q and qdot parts).
        let mut dy = y.clone();
        kernel.rhs_inplace(t, &y, &mut dy);
        let mut dyg = DVector::zeros(2 * nf);
        reference.rhs_inplace(t, &yg, &mut dyg);
        for (_, off, cnt) in coords {
            for half in [0, n] {
                let a: Vec<f64> = (0..*cnt).map(|k| dy[half + off + k]).collect();
                let b: Vec<f64> = (0..*cnt).map(|k| dyg[map[half + off + k]]).collect();
                w_rhs = w_rhs.max(rel(&a, &b, 1e-300));
            }
        }
        // Outputs, by name.
        let names = kernel.output_names().to_vec();
        let mut out = vec![0.0; names.len()];
        kernel.outputs_inplace(&y, &mut out);
        let gnames = reference.output_names().to_vec();
        let mut outg = vec![0.0; gnames.len()];
        reference.outputs_inplace(&yg, &mut outg);
        for (k, name) in names.iter().enumerate() {
            let g = gnames
                .iter()
                .position(|x| x == name)
                .expect("output in the generic system");
            w_out = w_out.max(rel(&[out[k]], &[outg[g]], 1e-300));
        }
        // Jacobian.
        let mut jac: OMatrix<f64, K::Dim, K::Dim> =
            OMatrix::zeros_generic(kernel.dim(), kernel.dim());
        kernel.jacobian_inplace(t, &mut jac);
        let mut jacg = DMatrix::zeros(2 * nf, 2 * nf);
        reference.jacobian_inplace(t, &mut jacg);
        w_jac = w_jac.max(rel_rows(&rows_of(&jac), &jacg, &map, &map));
        // Physical matrices.
        let p = physical(t);
        let qmap = &map[..n];
        w_phys = w_phys.max(rel_rows(&p.mass, reference.mass_matrix(), qmap, qmap));
        w_phys = w_phys.max(rel_rows(
            &p.stiffness,
            &reference.stiffness_at(t),
            qmap,
            qmap,
        ));
        w_phys = w_phys.max(rel_rows(
            &p.gyroscopic,
            &reference.gyroscopic_at(t),
            qmap,
            qmap,
        ));
        let fg = reference.forcing_at(t);
        let fk: Vec<f64> = qmap.iter().map(|&i| fg[i]).collect();
        w_phys = w_phys.max(rel(&p.forcing, &fk, 1e-300));
    }
    eprintln!(
        "{label}: N = {}, worst relative: rhs {w_rhs:.1e}, outputs {w_out:.1e}, jacobian {w_jac:.1e}, matrices {w_phys:.1e}",
        2 * n
    );
    assert!(w_rhs <= TOL, "{label}: rhs differs by {w_rhs:e}");
    assert!(w_out <= TOL, "{label}: outputs differ by {w_out:e}");
    assert!(w_jac <= TOL, "{label}: jacobian differs by {w_jac:e}");
    assert!(w_phys <= TOL, "{label}: matrices differ by {w_phys:e}");
}

macro_rules! physical {
    ($k:expr) => {
        &|t: f64| Physical {
            mass: rows_of(&$k.mass_matrix()),
            stiffness: rows_of(&$k.stiffness_at(t)),
            gyroscopic: rows_of(&$k.gyroscopic_at(t)),
            forcing: $k.forcing_at(t).iter().copied().collect(),
        }
    };
}

/// `check_kernel!(test_name, model, [mu1, mu2, mu3], motion, |m| constructor, time_invariant)`
macro_rules! check_kernel {
    ($name:ident, $model:literal, $mu:expr, $motion:expr, $ctor:expr, $ti:expr) => {
        #[test]
        fn $name() {
            let sys = derived($model);
            let modes = modes3(sys, $mu);
            let kernel = ($ctor)($motion);
            let reference = generic(sys, &modes, $motion);
            let coords = coords_of(&kernel);
            check(
                stringify!($name),
                &kernel,
                &coords,
                &reference,
                physical!(kernel),
                $ti,
            );
        }
    };
}

/// The `COORDINATES` constant of a kernel, through a tiny trait so that the
/// macro can take any kernel type.
trait Coords {
    fn coords(&self) -> Vec<(&'static str, usize, usize)>;
}

macro_rules! impl_coords {
    ($($t:ty),* $(,)?) => {
        $(impl<M: MotionSource> Coords for $t {
            fn coords(&self) -> Vec<(&'static str, usize, usize)> {
                Self::COORDINATES.to_vec()
            }
        })*
    };
}

impl_coords!(
    cl::ClFull<M>,
    cl::ClSpinUp<M>,
    cl::ClAxialRotation<M>,
    cl::ClAxialAcceleration<M>,
    cl::ClLateralTranslation<M>,
    cl::ClAxialTranslation<M>,
    hdv::HdvFull<M>,
    hdv::HdvSpinUp<M>,
    hdv::HdvAxialRotation<M>,
    hdv::HdvAxialAcceleration<M>,
    hdv::HdvLateralTranslation<M>,
    hdv::HdvAxialTranslation<M>,
    cl_runtime::ClFull<M>,
    cl_runtime::ClAxialRotation<M>,
    hdv_runtime::HdvFull<M>,
    hdv_runtime::HdvAxialRotation<M>,
    cl_params::ClAxialRotation<M>,
    cl_params::ClAxialAcceleration<M>,
    cl_params::ClSpinUpTip<M>,
    hdv_params::HdvAxialRotation<M>,
    hdv_params::HdvAxialAcceleration<M>,
    hdv_params::HdvSpinUpTip<M>,
);

fn coords_of(k: &impl Coords) -> Vec<(&'static str, usize, usize)> {
    k.coords()
}

use harness::{
    axial_acceleration, axial_rotation, axial_translation, everything, lateral_translation, spin_up,
};

const M233: [usize; 3] = [2, 3, 3];

check_kernel!(cl_full, "cl", M233, everything, cl::ClFull::new, false);
check_kernel!(cl_spin_up, "cl", M233, spin_up, cl::ClSpinUp::new, false);
check_kernel!(
    cl_axial_rotation,
    "cl",
    M233,
    axial_rotation,
    cl::ClAxialRotation::new,
    true
);
check_kernel!(
    cl_axial_acceleration,
    "cl",
    M233,
    axial_acceleration,
    cl::ClAxialAcceleration::new,
    true
);
check_kernel!(
    cl_lateral_translation,
    "cl",
    M233,
    lateral_translation,
    cl::ClLateralTranslation::new,
    false
);
check_kernel!(
    cl_axial_translation,
    "cl",
    M233,
    axial_translation,
    cl::ClAxialTranslation::new,
    false
);
check_kernel!(hdv_full, "hdv", M233, everything, hdv::HdvFull::new, false);
check_kernel!(
    hdv_spin_up,
    "hdv",
    M233,
    spin_up,
    hdv::HdvSpinUp::new,
    false
);
check_kernel!(
    hdv_axial_rotation,
    "hdv",
    M233,
    axial_rotation,
    hdv::HdvAxialRotation::new,
    true
);
check_kernel!(
    hdv_axial_acceleration,
    "hdv",
    M233,
    axial_acceleration,
    hdv::HdvAxialAcceleration::new,
    true
);
check_kernel!(
    hdv_lateral_translation,
    "hdv",
    M233,
    lateral_translation,
    hdv::HdvLateralTranslation::new,
    false
);
check_kernel!(
    hdv_axial_translation,
    "hdv",
    M233,
    axial_translation,
    hdv::HdvAxialTranslation::new,
    false
);

// Run-time beam properties (kernels assembled at construction).
const M122: [usize; 3] = [1, 2, 2];
fn beam() -> &'static [(&'static str, f64)] {
    &harness::BEAM
}
check_kernel!(
    cl_runtime_full,
    "cl",
    M122,
    everything,
    |m| cl_runtime::ClFull::new(m, beam()).unwrap(),
    false
);
check_kernel!(
    hdv_runtime_full,
    "hdv",
    M122,
    everything,
    |m| hdv_runtime::HdvFull::new(m, beam()).unwrap(),
    false
);

fn rotation_2_5(_t: f64, m: &mut [[f64; 2]]) {
    harness::set(m, "w1", [2.5, 0.0]);
}
check_kernel!(
    cl_runtime_axial_rotation,
    "cl",
    M122,
    rotation_2_5,
    |m| cl_runtime::ClAxialRotation::new(m, beam(), 2.5).unwrap(),
    true
);
check_kernel!(
    hdv_runtime_axial_rotation,
    "hdv",
    M122,
    rotation_2_5,
    |m| hdv_runtime::HdvAxialRotation::new(m, beam(), 2.5).unwrap(),
    true
);

// Run-time constant signals (beam baked).
const M222: [usize; 3] = [2, 2, 2];
fn acceleration_7(t: f64, m: &mut [[f64; 2]]) {
    harness::set(m, "v1", [7.0 * t, 7.0]);
}
fn spin_up_with_v1(t: f64, m: &mut [[f64; 2]]) {
    spin_up(t, m);
    harness::set(m, "v1", [4.0, 0.0]);
}
check_kernel!(
    cl_params_axial_rotation,
    "cl",
    M222,
    rotation_2_5,
    |m| cl_params::ClAxialRotation::new(m, 2.5),
    true
);
check_kernel!(
    hdv_params_axial_rotation,
    "hdv",
    M222,
    rotation_2_5,
    |m| hdv_params::HdvAxialRotation::new(m, 2.5),
    true
);
check_kernel!(
    cl_params_axial_acceleration,
    "cl",
    M222,
    acceleration_7,
    |m| cl_params::ClAxialAcceleration::new(m, 7.0),
    true
);
check_kernel!(
    hdv_params_axial_acceleration,
    "hdv",
    M222,
    acceleration_7,
    |m| hdv_params::HdvAxialAcceleration::new(m, 7.0),
    true
);
check_kernel!(
    cl_params_spin_up_tip,
    "cl",
    M222,
    spin_up_with_v1,
    |m| cl_params::ClSpinUpTip::new(m, 4.0),
    false
);
check_kernel!(
    hdv_params_spin_up_tip,
    "hdv",
    M222,
    spin_up_with_v1,
    |m| hdv_params::HdvSpinUpTip::new(m, 4.0),
    false
);

/// Constant-motion scenes expose `y' = A y + b` with the same right-hand side.
#[test]
fn time_invariant_system_matrix() {
    let k = hdv::HdvAxialAcceleration::new(axial_acceleration);
    let (a, b) = (k.system_matrix(), k.system_offset());
    let mut rng = Rng(7);
    let y = nalgebra::SVector::<
        f64,
        { hdv::HdvAxialAcceleration::<harness::MotionFn>::STATE_DIM },
    >::from_fn(|_, _| rng.uniform());
    let mut dy = y;
    k.rhs_inplace(3.0, &y, &mut dy);
    assert!((a * y + b - dy).norm() <= 1e-12 * dy.norm());
    let k = cl_params::ClAxialRotation::new(rotation_2_5, 2.5);
    let mut dy = nalgebra::SVector::<f64, 8>::zeros();
    let y = nalgebra::SVector::<f64, 8>::from_fn(|i, _| (i as f64).sin());
    k.rhs_inplace(0.0, &y, &mut dy);
    assert!((k.system_matrix() * y + k.system_offset() - dy).norm() <= 1e-12 * dy.norm());
}

/// Kernels built from a motion by signal name (`from_motion`) agree with the
/// same motion given as a function, and reject a signal the model lacks.
#[test]
fn kernels_from_a_motion_by_name() {
    use kanegen_runtime::profile::{Motion, Profile};
    assert_eq!(hdv::HdvFull::<harness::MotionFn>::SIGNALS, harness::SIGNALS);
    assert_eq!(
        derived("hdv").signals,
        hdv::HdvSpinUp::<harness::MotionFn>::SIGNALS
    );
    let spin = Motion::at_rest().with("w3", Profile::spin_up(6.0, 15.0));
    let by_name = hdv::HdvSpinUp::from_motion(&spin).unwrap();
    let by_fn = hdv::HdvSpinUp::new(spin_up as harness::MotionFn);
    let with_v1 = spin.clone().with("v1", Profile::constant(4.0));
    let params_by_name = cl_params::ClSpinUpTip::from_motion(&with_v1, 4.0).unwrap();
    let params_by_fn = cl_params::ClSpinUpTip::new(spin_up_with_v1 as harness::MotionFn, 4.0);
    let runtime_by_name = cl_runtime::ClFull::from_motion(&with_v1, beam()).unwrap();
    let runtime_by_fn =
        cl_runtime::ClFull::new(spin_up_with_v1 as harness::MotionFn, beam()).unwrap();
    let mut rng = Rng(11);
    for t in [0.0, 2.5, 7.5, 14.0, 20.0] {
        let y = nalgebra::SVector::<f64, 10>::from_fn(|_, _| 1e-2 * rng.uniform());
        let (mut a, mut b) = (y, y);
        by_name.rhs_inplace(t, &y, &mut a);
        by_fn.rhs_inplace(t, &y, &mut b);
        assert!(rel(a.as_slice(), b.as_slice(), 1e-300) <= TOL, "t = {t}");
        let y = nalgebra::SVector::<f64, 8>::from_fn(|_, _| 1e-2 * rng.uniform());
        let (mut a, mut b) = (y, y);
        params_by_name.rhs_inplace(t, &y, &mut a);
        params_by_fn.rhs_inplace(t, &y, &mut b);
        assert!(rel(a.as_slice(), b.as_slice(), 1e-300) <= TOL, "t = {t}");
        let y = nalgebra::SVector::<f64, 10>::from_fn(|_, _| 1e-2 * rng.uniform());
        let (mut a, mut b) = (y, y);
        runtime_by_name.rhs_inplace(t, &y, &mut a);
        runtime_by_fn.rhs_inplace(t, &y, &mut b);
        assert!(rel(a.as_slice(), b.as_slice(), 1e-300) <= TOL, "t = {t}");
    }
    let typo = Motion::at_rest().with("w4", Profile::constant(1.0));
    let e = hdv::HdvSpinUp::from_motion(&typo).unwrap_err();
    assert_eq!(
        e.to_string(),
        "unknown motion signal `w4` (the model's signals: w1, w2, w3, v1, v2, v3)"
    );
    assert!(matches!(
        cl_runtime::ClFull::from_motion(&typo, beam()),
        Err(kanegen_runtime::kernels::KernelError::UnknownSignal(_))
    ));
}
