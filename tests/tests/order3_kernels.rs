//! `build.rs` kernels of `hdv` derived to order 3 (products of coordinates,
//! modes (2, 3, 0); `Config::order(3)`) against the runtime's generic path
//! built from the same order-3 derived system, constants and mode counts
//! (`GenericSystem`, whose polynomial terms are assembled and evaluated
//! independently of the emitter: `runtime/src/generic/poly.rs`):
//!
//! - the right-hand side and the outputs at random states and times;
//! - the kernel's analytic `jacobian_at_inplace` against central finite
//!   differences of its own right-hand side;
//! - a short Radau5 integration through the kernel and through the generic
//!   path.
//!
//! The states are large enough for the products to matter (tip deflections
//! of a few percent of the length up to ~0.3 L): each check also asserts
//! that the order-3 right-hand side differs from the order-1 one there.

use kanegen_runtime::generic::GenericSystem;
use kanegen_runtime::integrate::{Method, SolverOptions, solve};
use kanegen_runtime::ir::DerivedSystem;
use kanegen_runtime::system::{FirstOrderSystem, Outputs};
use kanegen_tests::harness::{
    self, MotionFn, Rng, generic, jacobian_error, modes3, output_error, rel, state_map,
};
use kanegen_tests::hdv3::{HdvLateralTranslation, HdvSpinUp};
use nalgebra::{DVector, OVector, U1};
use std::sync::OnceLock;

/// The mode counts of the `hdv3` kernels in `build.rs`.
const MODES: [usize; 3] = [2, 3, 0];

fn derived(order: u8) -> &'static DerivedSystem {
    static ONE: OnceLock<DerivedSystem> = OnceLock::new();
    static THREE: OnceLock<DerivedSystem> = OnceLock::new();
    let cell = if order == 1 { &ONE } else { &THREE };
    cell.get_or_init(|| {
        kanegen::derive_model_order("hdv", order)
            .expect("derive")
            .system
    })
}

fn reference(order: u8, motion: MotionFn) -> GenericSystem<MotionFn> {
    let sys = derived(order);
    generic(sys, &modes3(sys, MODES), motion)
}

/// Kernel and generic path assemble the same tensors by the same quadrature
/// but evaluate them differently (baked sparse tables merged over index
/// permutations and a fixed-size LU of `M + M2(q)`, versus dense tensor
/// contractions and a dynamic LU of `M(q)`): round-off of sums of a few
/// hundred terms and one solve of a well-conditioned 5 x 5 mass matrix,
/// relative to the largest entry of the generic right-hand side.
const RHS_TOL: f64 = 1e-12;

/// Central differences with step `h = 1e-6 max(1, |y_j|)` have truncation
/// error `h^2 |f'''| / 6` and round-off `eps |f| / h`, both near `1e-10`
/// relative for these polynomial right-hand sides (the stiff axial rows
/// make `|f|` large next to single Jacobian entries); the tolerance, relative
/// to the largest Jacobian entry, leaves three orders of margin over that
/// and is still far below any error of a missing or wrong term (which would
/// be of the size of the product terms' share, asserted `> 1e-3` below).
const JAC_TOL: f64 = 1e-7;

/// A state `[q; qdot]` in the kernel's layout: coordinates of amplitude
/// `aq`, rates of amplitude `av`.
fn random_state<K: FirstOrderSystem>(k: &K, rng: &mut Rng, aq: f64, av: f64) -> OVector<f64, K::Dim>
where
    nalgebra::DefaultAllocator:
        nalgebra::allocator::Allocator<K::Dim> + nalgebra::allocator::Allocator<K::Dim, K::Dim>,
{
    let mut y: OVector<f64, K::Dim> = OVector::zeros_generic(k.dim(), U1);
    let n = y.len() / 2;
    for (i, v) in y.iter_mut().enumerate() {
        *v = if i < n { aq } else { av } * rng.uniform();
    }
    y
}

/// Kernel state to generic state (zero where the kernel has no coordinate).
fn to_generic(y: &[f64], map: &[usize], dim: usize) -> DVector<f64> {
    let mut yg = DVector::zeros(dim);
    for (i, v) in y.iter().enumerate() {
        yg[map[i]] = *v;
    }
    yg
}

fn check<K>(label: &str, kernel: &K, coords: &[(&'static str, usize, usize)], motion: MotionFn)
where
    K: FirstOrderSystem + Outputs<OutDim = <K as FirstOrderSystem>::Dim>,
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim>
        + nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim, <K as FirstOrderSystem>::Dim>,
{
    assert!(
        !kernel.is_affine(),
        "{label}: an order-3 kernel is not affine"
    );
    let (g3, g1) = (reference(3, motion), reference(1, motion));
    let full: Vec<(&str, usize, usize)> = g3
        .coordinate_layout()
        .iter()
        .map(|b| (b.field.as_str(), b.offset, b.count))
        .collect();
    let map = state_map(coords, &full);
    let ng = 2 * g3.coordinate_count();
    let mut rng = Rng(0x5eed_0003 ^ label.len() as u64);
    let (mut w_rhs, mut w_out, mut w_jac, mut nonlinear) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for sample in 0..12 {
        let t = 10.0 * (rng.uniform() + 1.0);
        // From small to large amplitudes (q = 0.7 is a tip deflection of 1.4 m).
        let aq = [0.02, 0.2, 0.7][sample % 3];
        let y = random_state(kernel, &mut rng, aq, 2.0 * aq);
        let yg = to_generic(y.as_slice(), &map, ng);
        let mut dy = y.clone();
        kernel.rhs_inplace(t, &y, &mut dy);
        let (mut d3, mut d1) = (DVector::zeros(ng), DVector::zeros(ng));
        g3.rhs_inplace(t, &yg, &mut d3);
        g1.rhs_inplace(t, &yg, &mut d1);
        let b3: Vec<f64> = map.iter().map(|&j| d3[j]).collect();
        let b1: Vec<f64> = map.iter().map(|&j| d1[j]).collect();
        w_rhs = w_rhs.max(rel(dy.as_slice(), &b3, 1e-300));
        nonlinear = nonlinear.max(rel(&b1, &b3, 1e-300));
        w_out = w_out.max(output_error(kernel, &y, &g3, &yg));
        w_jac = w_jac.max(jacobian_error(kernel, t, &y));
    }
    eprintln!(
        "{label}: rhs {w_rhs:.1e}, outputs {w_out:.1e}, jacobian vs central differences \
         {w_jac:.1e}; order 3 vs order 1 rhs {nonlinear:.1e}"
    );
    assert!(w_rhs <= RHS_TOL, "{label}: rhs differs by {w_rhs:e}");
    assert!(w_out <= RHS_TOL, "{label}: outputs differ by {w_out:e}");
    assert!(w_jac <= JAC_TOL, "{label}: jacobian differs by {w_jac:e}");
    assert!(
        nonlinear > 1e-3,
        "{label}: the products do not show ({nonlinear:e})"
    );
}

#[test]
fn lateral_translation_matches_the_generic_path() {
    let m: MotionFn = harness::lateral_translation;
    // `s` is kept only because of the u2 u2 products (order 1 drops it).
    let fields: Vec<&str> = HdvLateralTranslation::<MotionFn>::COORDINATES
        .iter()
        .map(|c| c.0)
        .collect();
    assert_eq!(fields, ["s", "u2"]);
    check(
        "lateral_translation",
        &HdvLateralTranslation::new(m),
        &HdvLateralTranslation::<MotionFn>::COORDINATES,
        m,
    );
}

#[test]
fn spin_up_matches_the_generic_path() {
    let m: MotionFn = harness::spin_up;
    check(
        "spin_up",
        &HdvSpinUp::new(m),
        &HdvSpinUp::<MotionFn>::COORDINATES,
        m,
    );
}

/// Both integrations are converged far below the compared difference
/// (`rtol = 1e-10`, `atol = 1e-12`): they differ by the error control's
/// different step sequences (the Newton iterations see Jacobians equal to
/// round-off, not bitwise), so the outputs agree to a small multiple of
/// `rtol` times the growth of errors over the span; `1e-8` relative to the
/// largest state entry of the trajectory leaves that margin.
const INTEGRATION_TOL: f64 = 1e-8;

fn integrate_both<K>(
    label: &str,
    kernel: &K,
    coords: &[(&'static str, usize, usize)],
    motion: MotionFn,
    y0: &[f64],
    t_end: f64,
) where
    K: FirstOrderSystem,
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim>
        + nalgebra::allocator::Allocator<<K as FirstOrderSystem>::Dim, <K as FirstOrderSystem>::Dim>,
{
    let g = reference(3, motion);
    let full: Vec<(&str, usize, usize)> = g
        .coordinate_layout()
        .iter()
        .map(|b| (b.field.as_str(), b.offset, b.count))
        .collect();
    let map = state_map(coords, &full);
    let ng = 2 * g.coordinate_count();
    let mut yk: OVector<f64, K::Dim> = OVector::zeros_generic(kernel.dim(), U1);
    yk.copy_from_slice(y0);
    let yg = to_generic(y0, &map, ng);
    let mut options = SolverOptions::with_method(Method::Radau5);
    options.rtol = 1e-10;
    options.atol = 1e-12;
    let times: Vec<f64> = (1..=20).map(|k| t_end * f64::from(k) / 20.0).collect();
    let a = solve::<K>(kernel, 0.0, &yk, &times, &options).expect("kernel integrates");
    let b = solve::<GenericSystem<MotionFn>>(&g, 0.0, &yg, &times, &options)
        .expect("generic integrates");
    let scale = b
        .states
        .iter()
        .flat_map(|s| s.iter())
        .fold(1e-300, |m: f64, v| m.max(v.abs()));
    let mut worst = 0.0f64;
    for (sa, sb) in a.states.iter().zip(&b.states) {
        for (i, &j) in map.iter().enumerate() {
            worst = worst.max((sa[i] - sb[j]).abs() / scale);
        }
    }
    eprintln!(
        "{label}: Radau5 kernel vs generic over [0, {t_end}]: {worst:.1e} of {scale:.2e} \
         ({} and {} steps)",
        a.stats.accepted, b.stats.accepted
    );
    assert_eq!(a.states.len(), times.len());
    assert!(
        worst <= INTEGRATION_TOL,
        "{label}: trajectories differ by {worst:e}"
    );
}

#[test]
fn radau5_through_kernel_and_generic_path_agree() {
    // Lateral translation from a bent, moving start (q_u2 = 0.4: a tip
    // deflection of 0.8 m), so that the products act from the first step;
    // they excite the axial modes (near 760 and 2300 rad/s), which the error
    // control resolves: a short span keeps the step count in the thousands.
    let mut y0 = vec![0.0; HdvLateralTranslation::<MotionFn>::STATE_DIM];
    y0[2] = 0.4;
    y0[2 + 5] = 0.5;
    integrate_both(
        "lateral_translation",
        &HdvLateralTranslation::new(harness::lateral_translation as MotionFn),
        &HdvLateralTranslation::<MotionFn>::COORDINATES,
        harness::lateral_translation,
        &y0,
        0.25,
    );
    let y0 = vec![0.0; HdvSpinUp::<MotionFn>::STATE_DIM];
    integrate_both(
        "spin_up",
        &HdvSpinUp::new(harness::spin_up as MotionFn),
        &HdvSpinUp::<MotionFn>::COORDINATES,
        harness::spin_up,
        &y0,
        3.0,
    );
}
