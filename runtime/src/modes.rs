//! Mode families: the assumed-mode shape functions of the Rayleigh-Ritz
//! expansion `u(x, t) = sum_k phi_k(x) q_k(t)`.
//!
//! Every built-in family is *dimensionless* and normalized to unit mean
//! square, `int_0^L phi_k^2 dx = L`, so that generalized coordinates carry
//! the unit of length and mass matrices are `rho L` times a matrix of order
//! one, whatever the mode index. A user may plug in any other family (for
//! example tabulated finite-element shapes) by implementing [`ModeFamily`].
//!
//! Indices are 0-based throughout: `k = 0` is the fundamental mode.

use std::sync::OnceLock;

/// A family of shape functions on `[0, length]`.
///
/// The trait is object safe and `Send + Sync` so that one family value can be
/// shared by several fields and by parallel kernel evaluations.
pub trait ModeFamily: Send + Sync {
    /// The family's name (as used in model descriptions).
    fn name(&self) -> &str;

    /// Highest `x`-derivative order that [`ModeFamily::eval`] supports.
    /// Kernel assembly refuses kernels that need more.
    fn max_derivative(&self) -> u8;

    /// `d^derivative phi_k / dx^derivative` at the physical position `x` of a
    /// body of length `length`; `k` is 0-based, derivatives are taken in the
    /// physical variable `x` (not in `x / length`).
    fn eval(&self, k: usize, x: f64, length: f64, derivative: u8) -> f64;

    /// [`ModeFamily::eval`] at many positions at once, written into `out`
    /// (only `min(xs.len(), out.len())` entries are written). Tabulated
    /// families may override this to locate elements once per batch.
    fn eval_many(&self, k: usize, xs: &[f64], length: f64, derivative: u8, out: &mut [f64]) {
        for (o, &x) in out.iter_mut().zip(xs) {
            *o = self.eval(k, x, length, derivative);
        }
    }
}

/// `d^n/dt^n sin(t)` and `d^n/dt^n cos(t)` from `(sin t, cos t)`, by exact
/// quarter-turn rotation (no `t + n pi/2` rounding).
fn sin_cos_derivative(s: f64, c: f64, n: u8) -> (f64, f64) {
    match n % 4 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// Fixed-free bar modes `phi_k(x) = sqrt(2) sin((2k+1) pi x / (2L))`
/// (0-based `k`), the axial eigenfunctions of a uniform clamped-free rod.
///
/// Orthonormal in the sense `int_0^L phi_i phi_j dx = L delta_ij`; any
/// derivative order is available in closed form. The tip value is
/// `sqrt(2) (-1)^k` (the textbook sign, kept because axial tip values rarely
/// matter for initial conditions).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Axial;

impl ModeFamily for Axial {
    fn name(&self) -> &str {
        "axial"
    }

    fn max_derivative(&self) -> u8 {
        u8::MAX
    }

    fn eval(&self, k: usize, x: f64, length: f64, derivative: u8) -> f64 {
        let omega = (2 * k + 1) as f64 * std::f64::consts::PI / (2.0 * length);
        let (s, c) = (omega * x).sin_cos();
        let (ds, _) = sin_cos_derivative(s, c, derivative);
        std::f64::consts::SQRT_2 * omega.powi(i32::from(derivative)) * ds
    }
}

/// Number of clamped-free roots precomputed once and shared.
const CACHED_ROOTS: usize = 256;

fn root_cache() -> &'static [f64] {
    static ROOTS: OnceLock<Vec<f64>> = OnceLock::new();
    ROOTS.get_or_init(|| (0..CACHED_ROOTS).map(compute_cantilever_root).collect())
}

/// Newton's method on `cos K + sech K = 0`, which has the same roots as the
/// clamped-free frequency equation `1 + cos K cosh K = 0` but stays `O(1)`
/// for large `K` (the `cosh` form overflows past `K ~ 710` and has a huge
/// slope that ruins the Newton step's precision).
fn compute_cantilever_root(k: usize) -> f64 {
    let mut root = if k == 0 {
        1.875_104_068_711_961
    } else {
        (2 * k + 1) as f64 * std::f64::consts::FRAC_PI_2
    };
    for _ in 0..100 {
        let e = (-root).exp();
        let sech = 2.0 * e / (1.0 + e * e);
        let tanh = (1.0 - e * e) / (1.0 + e * e);
        let (s, c) = root.sin_cos();
        let f = c + sech;
        let df = -s - sech * tanh;
        let step = f / df;
        root -= step;
        if step.abs() <= 2.0 * f64::EPSILON * root {
            break;
        }
    }
    root
}

/// The `k`-th (0-based) root `K_k = beta_k L` of `1 + cos K cosh K = 0`:
/// `1.8751040687, 4.6940911330, 7.8547574382, ...`, to full double
/// precision. The first 256 are computed once and cached.
#[must_use]
pub fn cantilever_root(k: usize) -> f64 {
    root_cache()
        .get(k)
        .copied()
        .unwrap_or_else(|| compute_cantilever_root(k))
}

/// Clamped-free Euler-Bernoulli beam eigenfunctions.
///
/// Textbook form, with `xi = K_k x / L` and `sigma_k = (cosh K + cos K) /
/// (sinh K + sin K)`:
/// `cosh xi - cos xi - sigma (sinh xi - sin xi)`, which already satisfies
/// `int_0^L phi^2 dx = L`. That form cancels two numbers of size `e^K / 2`
/// and loses all precision beyond about the 12th mode, so it is evaluated
/// here as
///
/// ```text
/// (1 - sigma)/2 e^xi + (1 + sigma)/2 e^-xi - cos xi + sigma sin xi,
/// (1 - sigma) e^xi = (sin K - cos K - e^-K) e^(xi - K) / ((1 - e^-2K)/2 + e^-K sin K)
/// ```
///
/// in which every exponential decays (Goncalves, Brennan & Elliott, J. Sound
/// Vib. 301, 2007); it stays accurate to machine precision (relative to the
/// mode's amplitude) for hundreds of modes. Any derivative order is exact.
///
/// **Sign convention**: every mode is multiplied by `(-1)^k` relative to the
/// textbook form, so that the tip value is `phi_k(L) = +2` for every `k`
/// (a positive coordinate always means a positive tip deflection). As a
/// consequence the root curvature is `phi_k''(0) = 2 (-1)^k (K_k / L)^2` and
/// `int_0^L x phi_k dx = (-1)^k 2 L^2 / K_k^2`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cantilever;

impl Cantilever {
    /// The root `K_k = beta_k L` of mode `k` (see [`cantilever_root`]).
    #[must_use]
    pub fn root(k: usize) -> f64 {
        cantilever_root(k)
    }
}

impl ModeFamily for Cantilever {
    fn name(&self) -> &str {
        "bending"
    }

    fn max_derivative(&self) -> u8 {
        u8::MAX
    }

    fn eval(&self, k: usize, x: f64, length: f64, derivative: u8) -> f64 {
        let kk = cantilever_root(k);
        let beta = kk / length;
        let xi = beta * x;
        let e = (-kk).exp();
        let (sk, ck) = kk.sin_cos();
        // (sinh K + sin K) e^-K and (cosh K + cos K) e^-K, overflow free.
        let den = 0.5 * (1.0 - e * e) + sk * e;
        let sigma = (0.5 * (1.0 + e * e) + ck * e) / den;
        let grow = 0.5 * (sk - ck - e) / den * (xi - kk).exp();
        let decay = 0.5 * (1.0 + sigma) * (-xi).exp();
        let decay = if derivative % 2 == 1 { -decay } else { decay };
        let (s, c) = xi.sin_cos();
        let (ds, dc) = sin_cos_derivative(s, c, derivative);
        let value = grow + decay - dc + sigma * ds;
        let sign = if k.is_multiple_of(2) { 1.0 } else { -1.0 };
        sign * beta.powi(i32::from(derivative)) * value
    }
}

/// Polynomial admissible functions `phi_k(x) = (x / L)^(k + 2)`.
///
/// They satisfy the geometric (clamped) conditions `phi(0) = phi'(0) = 0` of
/// a cantilever but neither the natural ones nor orthogonality: the mass
/// matrix is a Hilbert-like matrix whose conditioning degrades quickly, so
/// use a handful of them only (they are the classical choice for checking a
/// derivation independently of the eigenfunctions). Tip value 1; any
/// derivative order is exact (zero beyond the degree).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Polynomial;

impl ModeFamily for Polynomial {
    fn name(&self) -> &str {
        "polynomial"
    }

    fn max_derivative(&self) -> u8 {
        u8::MAX
    }

    fn eval(&self, k: usize, x: f64, length: f64, derivative: u8) -> f64 {
        let power = k + 2;
        let d = usize::from(derivative);
        if d > power {
            return 0.0;
        }
        let coeff: f64 = (0..d).map(|m| (power - m) as f64).product();
        let exponent = i32::try_from(power - d).unwrap_or(i32::MAX);
        coeff * (x / length).powi(exponent) / length.powi(i32::from(derivative))
    }
}

/// Canonical names of the built-in families, as [`family_by_name`] accepts
/// them (it also accepts the aliases `bar` for `axial` and `cantilever` for
/// `bending`).
pub const FAMILY_NAMES: &[&str] = &["axial", "bending", "polynomial"];

/// The built-in family called `name` (canonical name or alias), or `None`.
#[must_use]
pub fn family_by_name(name: &str) -> Option<Box<dyn ModeFamily>> {
    match name {
        "axial" | "bar" => Some(Box::new(Axial)),
        "bending" | "cantilever" => Some(Box::new(Cantilever)),
        "polynomial" => Some(Box::new(Polynomial)),
        _ => None,
    }
}

/// The highest derivative order the built-in family `name` supports, or
/// `None` for an unknown name; lets the generator validate a description
/// without building a family.
#[must_use]
pub fn family_max_derivative(name: &str) -> Option<u8> {
    family_by_name(name).map(|f| f.max_derivative())
}
