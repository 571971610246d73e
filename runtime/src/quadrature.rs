//! Composite Gauss-Legendre quadrature for the spatial kernels.
//!
//! Mode functions oscillate more with the mode index, so a single high-order
//! rule is wasteful and fragile; instead the domain is split into panels
//! whose count grows with the highest mode involved, each panel carries a
//! fixed-order Gauss-Legendre rule (built once per order by the `gauss-quad`
//! crate and cached), and the panel count is doubled until two successive
//! estimates agree to the requested relative tolerance.
//!
//! Cumulative integrals `int_a^x f` at every node of the same grid (needed by
//! the nested integrals of the hybrid-deformation-variable kernels) use the
//! spectral integration matrix of each panel's Gauss rule, so nesting of any
//! depth stays on one node set.
//!
//! This module does not depend on the `solvers` feature: the generator uses
//! it at build time to bake kernels.

use gauss_quad::legendre::GaussLegendre;
use std::collections::HashMap;
use std::num::NonZeroUsize;
use std::sync::{Arc, Mutex, OnceLock};

/// Quadrature failures.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum QuadratureError {
    /// A Gauss rule of order zero was requested.
    #[error("a Gauss-Legendre rule needs at least one node")]
    ZeroOrder,
    /// A composite grid with no panel was requested.
    #[error("a composite grid needs at least one panel")]
    ZeroPanels,
    /// The interval end points are not finite.
    #[error("integration interval [{a}, {b}] is not finite")]
    InvalidInterval {
        /// Lower end.
        a: f64,
        /// Upper end.
        b: f64,
    },
    /// Doubling the panel count up to the limit did not reach the tolerance.
    #[error(
        "quadrature did not converge: relative change {rel_error:e} > tolerance {tolerance:e} at {panels} panels"
    )]
    NotConverged {
        /// Panel count of the last estimate.
        panels: usize,
        /// Last relative change between the `n` and `2n` panel estimates.
        rel_error: f64,
        /// Requested tolerance.
        tolerance: f64,
    },
}

/// A Gauss-Legendre rule on `[-1, 1]` with its spectral integration matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct GaussRule {
    nodes: Vec<f64>,
    weights: Vec<f64>,
    /// Row-major `n x n`: `int_{-1}^{t_m} p = sum_l S[m][l] f(t_l)` for the
    /// interpolating polynomial `p` of degree `n - 1` through the nodes.
    cumulative: Vec<f64>,
}

impl GaussRule {
    /// Build the `order`-point rule (nodes ascending).
    ///
    /// # Errors
    /// [`QuadratureError::ZeroOrder`] for `order == 0`.
    pub fn new(order: usize) -> Result<Self, QuadratureError> {
        let degree = NonZeroUsize::new(order).ok_or(QuadratureError::ZeroOrder)?;
        let mut pairs: Vec<(f64, f64)> = GaussLegendre::new(degree).as_node_weight_pairs().to_vec();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let nodes: Vec<f64> = pairs.iter().map(|p| p.0).collect();
        let weights: Vec<f64> = pairs.iter().map(|p| p.1).collect();
        let cumulative = integration_matrix(&nodes, &weights);
        Ok(GaussRule {
            nodes,
            weights,
            cumulative,
        })
    }

    /// Number of nodes.
    #[must_use]
    pub fn order(&self) -> usize {
        self.nodes.len()
    }

    /// Nodes on `[-1, 1]`, ascending.
    #[must_use]
    pub fn nodes(&self) -> &[f64] {
        &self.nodes
    }

    /// Weights on `[-1, 1]` (they sum to 2).
    #[must_use]
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The row-major spectral integration matrix `S` (see the module docs).
    #[must_use]
    pub fn cumulative_matrix(&self) -> &[f64] {
        &self.cumulative
    }

    /// `int_a^b f` by this single rule.
    pub fn integrate(&self, a: f64, b: f64, mut f: impl FnMut(f64) -> f64) -> f64 {
        let half = 0.5 * (b - a);
        let mid = 0.5 * (b + a);
        half * self
            .nodes
            .iter()
            .zip(&self.weights)
            .map(|(t, w)| w * f(mid + half * t))
            .sum::<f64>()
    }
}

/// `S[m][l] = w_l [ (t_m + 1)/2 + sum_{k=1}^{n-1} P_k(t_l) (P_{k+1}(t_m) - P_{k-1}(t_m)) / 2 ]`:
/// the interpolant's Legendre coefficients are exact Gauss sums, and
/// `int_{-1}^t P_k = (P_{k+1} - P_{k-1}) / (2k + 1)`.
fn integration_matrix(nodes: &[f64], weights: &[f64]) -> Vec<f64> {
    let n = nodes.len();
    // legendre[l][k] = P_k(t_l), k = 0..=n
    let table: Vec<Vec<f64>> = nodes
        .iter()
        .map(|&t| {
            let mut p = vec![0.0; n + 1];
            p[0] = 1.0;
            if n >= 1 {
                p[1] = t;
            }
            for k in 1..n {
                p[k + 1] = ((2 * k + 1) as f64 * t * p[k] - k as f64 * p[k - 1]) / (k + 1) as f64;
            }
            p
        })
        .collect();
    let mut s = vec![0.0; n * n];
    for m in 0..n {
        let pm = &table[m];
        for l in 0..n {
            let pl = &table[l];
            let mut acc = 0.5 * (nodes[m] + 1.0);
            for k in 1..n {
                acc += 0.5 * pl[k] * (pm[k + 1] - pm[k - 1]);
            }
            s[m * n + l] = weights[l] * acc;
        }
    }
    s
}

/// The cached `order`-point rule: rules are built once per order per process.
///
/// # Errors
/// [`QuadratureError::ZeroOrder`] for `order == 0`.
pub fn gauss_rule(order: usize) -> Result<Arc<GaussRule>, QuadratureError> {
    static CACHE: OnceLock<Mutex<HashMap<usize, Arc<GaussRule>>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Ok(map) = cache.lock()
        && let Some(rule) = map.get(&order)
    {
        return Ok(Arc::clone(rule));
    }
    let rule = Arc::new(GaussRule::new(order)?);
    if let Ok(mut map) = cache.lock() {
        map.insert(order, Arc::clone(&rule));
    }
    Ok(rule)
}

/// Equal panels on `[a, b]`, each with the same Gauss rule; node `p * order + m`
/// is node `m` of panel `p`, so nodes are ascending when `a < b`.
///
/// `b < a` is allowed and integrates in the negative direction (as `int_a^b`
/// should).
#[derive(Debug, Clone)]
pub struct CompositeGrid {
    a: f64,
    b: f64,
    panels: usize,
    rule: Arc<GaussRule>,
    nodes: Vec<f64>,
    weights: Vec<f64>,
}

impl CompositeGrid {
    /// Build the grid.
    ///
    /// # Errors
    /// Zero panels or order, or non-finite end points.
    pub fn new(a: f64, b: f64, panels: usize, order: usize) -> Result<Self, QuadratureError> {
        if !a.is_finite() || !b.is_finite() {
            return Err(QuadratureError::InvalidInterval { a, b });
        }
        if panels == 0 {
            return Err(QuadratureError::ZeroPanels);
        }
        let rule = gauss_rule(order)?;
        let h = (b - a) / panels as f64;
        let mut nodes = Vec::with_capacity(panels * order);
        let mut weights = Vec::with_capacity(panels * order);
        for p in 0..panels {
            let start = a + p as f64 * h;
            for (t, w) in rule.nodes().iter().zip(rule.weights()) {
                nodes.push(start + 0.5 * h * (t + 1.0));
                weights.push(0.5 * h * w);
            }
        }
        Ok(CompositeGrid {
            a,
            b,
            panels,
            rule,
            nodes,
            weights,
        })
    }

    /// Lower end.
    #[must_use]
    pub fn lower(&self) -> f64 {
        self.a
    }

    /// Upper end.
    #[must_use]
    pub fn upper(&self) -> f64 {
        self.b
    }

    /// Number of panels.
    #[must_use]
    pub fn panels(&self) -> usize {
        self.panels
    }

    /// Nodes per panel.
    #[must_use]
    pub fn order(&self) -> usize {
        self.rule.order()
    }

    /// All nodes.
    #[must_use]
    pub fn nodes(&self) -> &[f64] {
        &self.nodes
    }

    /// All weights (already scaled to the panels).
    #[must_use]
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// `int_a^b f` from the values of `f` at [`CompositeGrid::nodes`]
    /// (extra values are ignored, missing ones count as zero).
    #[must_use]
    pub fn integrate_values(&self, values: &[f64]) -> f64 {
        self.weights.iter().zip(values).map(|(w, v)| w * v).sum()
    }

    /// `int_a^b f`, evaluating `f` at the nodes.
    pub fn integrate(&self, mut f: impl FnMut(f64) -> f64) -> f64 {
        self.nodes
            .iter()
            .zip(&self.weights)
            .map(|(&x, w)| w * f(x))
            .sum()
    }

    /// Cumulative integrals `out[n] = int_a^{x_n} f` at every node, from the
    /// values of `f` at the nodes: completed panels by their Gauss sums, the
    /// current panel by the spectral integration matrix. Both slices must
    /// have `nodes().len()` entries (shorter slices are processed as far as
    /// they go).
    pub fn cumulative(&self, values: &[f64], out: &mut [f64]) {
        let n = self.rule.order();
        let half = 0.5 * (self.b - self.a) / self.panels as f64;
        let s = self.rule.cumulative_matrix();
        let w = self.rule.weights();
        let mut start = 0.0;
        for p in 0..self.panels {
            let base = p * n;
            if base + n > values.len() || base + n > out.len() {
                break;
            }
            let f = &values[base..base + n];
            for m in 0..n {
                let row = &s[m * n..(m + 1) * n];
                let partial: f64 = row.iter().zip(f).map(|(a, b)| a * b).sum();
                out[base + m] = start + half * partial;
            }
            start += half * w.iter().zip(f).map(|(a, b)| a * b).sum::<f64>();
        }
    }

    /// [`CompositeGrid::cumulative`] overwriting `values` with the result
    /// (one panel-sized buffer instead of a second full-length one).
    pub fn cumulative_in_place(&self, values: &mut [f64]) {
        let n = self.rule.order();
        let half = 0.5 * (self.b - self.a) / self.panels as f64;
        let s = self.rule.cumulative_matrix();
        let w = self.rule.weights();
        let mut start = 0.0;
        let mut f = vec![0.0; n];
        for panel in values.chunks_exact_mut(n).take(self.panels) {
            f.copy_from_slice(panel);
            for (m, out) in panel.iter_mut().enumerate() {
                let row = &s[m * n..(m + 1) * n];
                let partial: f64 = row.iter().zip(&f).map(|(a, b)| a * b).sum();
                *out = start + half * partial;
            }
            start += half * w.iter().zip(&f).map(|(a, b)| a * b).sum::<f64>();
        }
    }
}

/// Settings of the adaptive composite quadrature.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadratureOptions {
    /// Gauss nodes per panel.
    pub order: usize,
    /// Target relative change between the `n` and `2n` panel estimates,
    /// relative to the magnitude of the integrand (`int |f|`).
    pub rel_tol: f64,
    /// Lower bound of the starting panel count.
    pub min_panels: usize,
    /// Give up (with [`QuadratureError::NotConverged`]) beyond this count.
    pub max_panels: usize,
}

impl Default for QuadratureOptions {
    /// 16 nodes per panel, `1e-13` relative, 4 to 16384 panels: enough for
    /// products of a few 100-mode eigenfunctions.
    fn default() -> Self {
        QuadratureOptions {
            order: 16,
            rel_tol: 1e-13,
            min_panels: 4,
            max_panels: 1 << 14,
        }
    }
}

/// A starting panel count for integrands built from mode functions: mode `k`
/// has about `k + 1` half waves, a product of factors adds their wave
/// numbers, and about one wave per panel is well inside what a 16-point rule
/// integrates to machine precision (the convergence check doubles from here).
#[must_use]
pub fn panels_for_modes(total_wave_number: usize, options: &QuadratureOptions) -> usize {
    options.min_panels.max(total_wave_number.div_ceil(2) + 2)
}

/// A converged estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Converged<T> {
    /// The finer estimate.
    pub value: T,
    /// Panel count of the finer estimate.
    pub panels: usize,
    /// Relative change between the two last estimates.
    pub rel_error: f64,
}

/// Evaluate `estimate` on `[a, b]` grids of `start, 2 start, 4 start, ...`
/// panels until two successive estimates agree,
/// `max |v_2n - v_n| <= rel_tol scale`, where `estimate` returns the values and a magnitude `scale`
/// (e.g. `max int |f|`) so that entries whose exact value is zero do not
/// demand an impossible relative accuracy.
///
/// # Errors
/// Whatever `estimate` returns, or [`QuadratureError::NotConverged`] (via
/// `From`) when `max_panels` is passed.
pub fn converge<E: From<QuadratureError>>(
    a: f64,
    b: f64,
    start_panels: usize,
    options: &QuadratureOptions,
    mut estimate: impl FnMut(&CompositeGrid) -> Result<(Vec<f64>, f64), E>,
) -> Result<Converged<Vec<f64>>, E> {
    let mut panels = start_panels.max(1);
    let (mut previous, _) = estimate(&CompositeGrid::new(a, b, panels, options.order)?)?;
    loop {
        let next_panels = panels.saturating_mul(2);
        let (values, scale) = estimate(&CompositeGrid::new(a, b, next_panels, options.order)?)?;
        let change = values
            .iter()
            .zip(&previous)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0_f64, f64::max);
        let scale = scale.abs().max(f64::MIN_POSITIVE);
        let rel_error = change / scale;
        if rel_error <= options.rel_tol {
            return Ok(Converged {
                value: values,
                panels: next_panels,
                rel_error,
            });
        }
        if !rel_error.is_finite() || next_panels >= options.max_panels {
            return Err(QuadratureError::NotConverged {
                panels: next_panels,
                rel_error,
                tolerance: options.rel_tol,
            }
            .into());
        }
        previous = values;
        panels = next_panels;
    }
}

/// `int_a^b f` to the tolerance of `options`, starting from `start_panels`
/// panels.
///
/// # Errors
/// [`QuadratureError`] for bad intervals or no convergence.
pub fn integrate(
    a: f64,
    b: f64,
    start_panels: usize,
    options: &QuadratureOptions,
    f: impl Fn(f64) -> f64,
) -> Result<Converged<f64>, QuadratureError> {
    let c = converge::<QuadratureError>(a, b, start_panels, options, |grid| {
        let mut value = 0.0;
        let mut magnitude = 0.0;
        for (&x, w) in grid.nodes().iter().zip(grid.weights()) {
            let fx = f(x);
            value += w * fx;
            magnitude += (w * fx).abs();
        }
        Ok((vec![value], magnitude))
    })?;
    Ok(Converged {
        value: c.value[0],
        panels: c.panels,
        rel_error: c.rel_error,
    })
}
