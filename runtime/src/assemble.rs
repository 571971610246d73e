//! Numerical evaluation of the IR's spatial kernels.
//!
//! A [`Kernel`] is `int_0^upper w(x) prod phi(x) prod N(x) dx` (or the same
//! integrand at a point), where each nested factor `N(x) = int_0^x ...` is
//! again an integrand. For a matrix kernel every factor is tabulated once on
//! the composite Gauss grid as an array over `(i, j, node)` — with a
//! singleton axis where the factor does not depend on that index — so mode
//! functions are evaluated once per (field, derivative) and never per matrix
//! entry. Nested integrals are cumulative integrals on the *same* grid
//! (completed panels by their Gauss sums, the current panel by its spectral
//! integration matrix, see [`crate::quadrature`]), so nesting of any depth
//! stays on one node set and the convergence check (`n` versus `2n` panels)
//! covers the nested approximation too.

use crate::ir::{Domain, Index, Integrand, Kernel, OutputTerm, WeightPoly};
use crate::modes::ModeFamily;
use crate::quadrature::{
    CompositeGrid, QuadratureError, QuadratureOptions, converge, panels_for_modes,
};
use nalgebra::DMatrix;
use std::collections::{BTreeMap, HashMap};
use std::sync::{Arc, Mutex};

/// Why a kernel could not be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum AssembleError {
    /// A weight polynomial names a constant with no value.
    #[error("no value for constant `{name}`")]
    UnknownConstant {
        /// The constant's name.
        name: String,
    },
    /// A kernel refers to a field the context does not know.
    #[error("unknown field `{field}`")]
    UnknownField {
        /// The field's name.
        field: String,
    },
    /// A kernel needs a derivative the field's family cannot provide.
    #[error(
        "field `{field}` (family `{family}`) supports derivatives up to {max}, kernel needs {derivative}"
    )]
    DerivativeTooHigh {
        /// The field's name.
        field: String,
        /// The family's name.
        family: String,
        /// Requested derivative.
        derivative: u8,
        /// The family's maximum.
        max: u8,
    },
    /// A mode factor's index does not match the row (`I`) or column (`J`)
    /// field the kernel is evaluated for.
    #[error(
        "mode factor of field `{field}` carries index {index:?}, but that index runs over {expected}"
    )]
    IndexMismatch {
        /// The factor's field.
        field: String,
        /// The factor's index.
        index: Index,
        /// What the index runs over in this evaluation.
        expected: String,
    },
    /// The domain (its upper end or a point) is not usable.
    #[error("invalid domain: {reason}")]
    InvalidDomain {
        /// What is wrong.
        reason: String,
    },
    /// A weight divides by a constant whose value is zero (or not finite).
    #[error("a kernel divides by constant `{name}`, whose value {value} is zero or not finite")]
    DivisionByConstant {
        /// The constant's name.
        name: String,
        /// Its value.
        value: f64,
    },
    /// A term multiplies more coordinate vectors than the evaluation has
    /// indices for.
    #[error("too many coordinate factors ({count}) for this kernel evaluation")]
    TooManyCoordinates {
        /// Number of coordinates in the term.
        count: usize,
    },
    /// The quadrature failed (typically: did not converge).
    #[error(transparent)]
    Quadrature(#[from] QuadratureError),
}

/// The mode family and mode count of one field.
#[derive(Clone, Copy)]
pub struct FieldModes<'a> {
    /// Shape functions of the field.
    pub family: &'a dyn ModeFamily,
    /// Number of modes (coordinates) kept.
    pub count: usize,
}

/// Cache key of a mode table on a composite grid.
#[derive(Clone, PartialEq, Eq, Hash)]
struct TableKey {
    field: String,
    derivative: u8,
    count: usize,
    a: u64,
    b: u64,
    panels: usize,
    order: usize,
}

/// Everything kernel evaluation needs besides the kernel: constant values,
/// the body's length, the fields' families and counts, quadrature settings.
///
/// It caches the mode tables of the grids it has used, so evaluating all of
/// a system's kernels with one context evaluates each mode function once per
/// grid.
pub struct KernelContext<'a> {
    constants: BTreeMap<String, f64>,
    upper: f64,
    fields: BTreeMap<String, FieldModes<'a>>,
    options: QuadratureOptions,
    cache: Mutex<HashMap<TableKey, Arc<Vec<f64>>>>,
}

/// Evaluate a polynomial of constants only (no `x`), e.g. a domain end.
///
/// # Errors
/// Unknown constants, or a polynomial that depends on `x`.
pub fn eval_constant_poly(
    poly: &WeightPoly,
    constants: &BTreeMap<String, f64>,
) -> Result<f64, AssembleError> {
    if poly.depends_on_x() {
        return Err(AssembleError::InvalidDomain {
            reason: "a domain end or point depends on the integration variable".into(),
        });
    }
    check_constants(poly, constants)?;
    Ok(poly.eval(0.0, &|c| constants.get(c).copied().unwrap_or(f64::NAN)))
}

fn check_constants(
    poly: &WeightPoly,
    constants: &BTreeMap<String, f64>,
) -> Result<(), AssembleError> {
    for m in &poly.terms {
        for (c, p) in &m.constants {
            match constants.get(c) {
                None => return Err(AssembleError::UnknownConstant { name: c.clone() }),
                Some(&value) if *p < 0 && !(value.is_finite() && value != 0.0) => {
                    return Err(AssembleError::DivisionByConstant {
                        name: c.clone(),
                        value,
                    });
                }
                Some(_) => {}
            }
        }
    }
    Ok(())
}

impl<'a> KernelContext<'a> {
    /// A context for `system`'s kernels: evaluates `system.domain_upper` with
    /// `constants`. Fields are added with [`KernelContext::add_field`].
    ///
    /// # Errors
    /// Unknown constants in the domain end, or a non-positive or non-finite
    /// length.
    pub fn new(
        system: &crate::ir::DerivedSystem,
        constants: BTreeMap<String, f64>,
    ) -> Result<Self, AssembleError> {
        let upper = eval_constant_poly(&system.domain_upper, &constants)?;
        Self::with_upper(constants, upper)
    }

    /// A context with an explicit body length `upper`.
    ///
    /// # Errors
    /// A non-positive or non-finite length.
    pub fn with_upper(constants: BTreeMap<String, f64>, upper: f64) -> Result<Self, AssembleError> {
        if !(upper.is_finite() && upper > 0.0) {
            return Err(AssembleError::InvalidDomain {
                reason: format!("body length {upper} is not a positive finite number"),
            });
        }
        Ok(KernelContext {
            constants,
            upper,
            fields: BTreeMap::new(),
            options: QuadratureOptions::default(),
            cache: Mutex::new(HashMap::new()),
        })
    }

    /// Register (or replace) a field's family and mode count.
    pub fn add_field(&mut self, name: impl Into<String>, family: &'a dyn ModeFamily, count: usize) {
        self.fields
            .insert(name.into(), FieldModes { family, count });
        if let Ok(mut c) = self.cache.lock() {
            c.clear();
        }
    }

    /// Builder form of [`KernelContext::add_field`].
    #[must_use]
    pub fn with_field(
        mut self,
        name: impl Into<String>,
        family: &'a dyn ModeFamily,
        count: usize,
    ) -> Self {
        self.add_field(name, family, count);
        self
    }

    /// Replace the quadrature settings.
    pub fn set_options(&mut self, options: QuadratureOptions) {
        self.options = options;
    }

    /// Builder form of [`KernelContext::set_options`].
    #[must_use]
    pub fn with_options(mut self, options: QuadratureOptions) -> Self {
        self.options = options;
        self
    }

    /// The body length (upper end of the domain).
    #[must_use]
    pub fn upper(&self) -> f64 {
        self.upper
    }

    /// The quadrature settings.
    #[must_use]
    pub fn options(&self) -> &QuadratureOptions {
        &self.options
    }

    /// All constant values.
    #[must_use]
    pub fn constants(&self) -> &BTreeMap<String, f64> {
        &self.constants
    }

    /// One constant's value.
    ///
    /// # Errors
    /// [`AssembleError::UnknownConstant`].
    pub fn constant(&self, name: &str) -> Result<f64, AssembleError> {
        self.constants
            .get(name)
            .copied()
            .ok_or_else(|| AssembleError::UnknownConstant { name: name.into() })
    }

    /// A field's family and count.
    #[must_use]
    pub fn field(&self, name: &str) -> Option<FieldModes<'a>> {
        self.fields.get(name).copied()
    }

    /// Evaluate a weight polynomial at `x`.
    ///
    /// # Errors
    /// [`AssembleError::UnknownConstant`].
    pub fn eval_weight(&self, poly: &WeightPoly, x: f64) -> Result<f64, AssembleError> {
        check_constants(poly, &self.constants)?;
        Ok(self.weight_unchecked(poly, x))
    }

    fn weight_unchecked(&self, poly: &WeightPoly, x: f64) -> f64 {
        poly.eval(x, &|c| self.constants.get(c).copied().unwrap_or(f64::NAN))
    }

    /// `count x xs.len()` row-major table of `d^derivative phi_k(x)`.
    fn mode_table(
        &self,
        field: &str,
        derivative: u8,
        xs: &[f64],
        grid: Option<&CompositeGrid>,
    ) -> Arc<Vec<f64>> {
        let Some(fm) = self.field(field) else {
            return Arc::new(Vec::new());
        };
        let key = grid.map(|g| TableKey {
            field: field.to_owned(),
            derivative,
            count: fm.count,
            a: g.lower().to_bits(),
            b: g.upper().to_bits(),
            panels: g.panels(),
            order: g.order(),
        });
        if let Some(key) = &key
            && let Ok(cache) = self.cache.lock()
            && let Some(t) = cache.get(key)
        {
            return Arc::clone(t);
        }
        let np = xs.len();
        let mut table = vec![0.0; fm.count * np];
        for k in 0..fm.count {
            fm.family.eval_many(
                k,
                xs,
                self.upper,
                derivative,
                &mut table[k * np..(k + 1) * np],
            );
        }
        let table = Arc::new(table);
        if let Some(key) = key
            && let Ok(mut cache) = self.cache.lock()
        {
            cache.insert(key, Arc::clone(&table));
        }
        table
    }
}

/// The four mode indices of a kernel, in [`Index`] order.
const AXES: usize = 4;

fn axis(index: Index) -> usize {
    match index {
        Index::I => 0,
        Index::J => 1,
        Index::K => 2,
        Index::L => 3,
    }
}

/// Values over `(i, j, k, l, node)`, a dimension being 1 where there is no
/// dependence on that index (broadcast).
struct Tab {
    dims: [usize; AXES],
    np: usize,
    data: Vec<f64>,
}

/// Every multi-index of `dims`, row-major (the last index fastest).
fn multi_indices(dims: [usize; AXES]) -> impl Iterator<Item = [usize; AXES]> {
    let total: usize = dims.iter().product();
    (0..total).map(move |mut flat| {
        let mut idx = [0; AXES];
        for a in (0..AXES).rev() {
            idx[a] = flat % dims[a];
            flat /= dims[a];
        }
        idx
    })
}

impl Tab {
    /// Position of `idx` (broadcast along singleton dimensions), in blocks.
    fn block(&self, idx: [usize; AXES]) -> usize {
        let mut b = 0;
        for a in 0..AXES {
            let i = if self.dims[a] == 1 { 0 } else { idx[a] };
            b = b * self.dims[a] + i;
        }
        b
    }

    fn at(&self, idx: [usize; AXES]) -> &[f64] {
        let start = self.block(idx) * self.np;
        &self.data[start..start + self.np]
    }

    /// Broadcast product of two tables, reusing the buffer of `other` when
    /// its shape is already the result's (the common case: a small local
    /// factor times a large nested table), to avoid a fresh allocation.
    fn mul_tab(self, mut other: Tab) -> Tab {
        let dims: [usize; AXES] = std::array::from_fn(|a| self.dims[a].max(other.dims[a]));
        if dims == other.dims {
            let np = other.np;
            for (b, idx) in multi_indices(dims).enumerate() {
                let a = self.at(idx);
                for (o, x) in other.data[b * np..(b + 1) * np].iter_mut().zip(a) {
                    *o *= x;
                }
            }
            other
        } else {
            let mut data = Vec::with_capacity(dims.iter().product::<usize>() * self.np);
            for idx in multi_indices(dims) {
                data.extend(self.at(idx).iter().zip(other.at(idx)).map(|(x, y)| x * y));
            }
            Tab {
                dims,
                np: self.np,
                data,
            }
        }
    }
}

/// The field and count each index runs over in one evaluation (`None`: the
/// kernel has no such index here).
struct Axes<'s>([Option<(&'s str, usize)>; AXES]);

struct Walk {
    wave_number: usize,
    nested: bool,
}

fn validate(
    integrand: &Integrand,
    axes: &Axes<'_>,
    ctx: &KernelContext<'_>,
    depth: usize,
    walk: &mut Walk,
) -> Result<(), AssembleError> {
    check_constants(&integrand.weight, &ctx.constants)?;
    if depth > 0 {
        walk.nested = true;
    }
    for m in &integrand.modes {
        let fm = ctx
            .field(&m.field)
            .ok_or_else(|| AssembleError::UnknownField {
                field: m.field.clone(),
            })?;
        if m.derivative > fm.family.max_derivative() {
            return Err(AssembleError::DerivativeTooHigh {
                field: m.field.clone(),
                family: fm.family.name().to_owned(),
                derivative: m.derivative,
                max: fm.family.max_derivative(),
            });
        }
        match axes.0[axis(m.index)] {
            Some((f, _)) if f == m.field => {}
            other => {
                return Err(AssembleError::IndexMismatch {
                    field: m.field.clone(),
                    index: m.index,
                    expected: other.map_or_else(
                        || "nothing (no such index here)".to_owned(),
                        |(f, _)| format!("field `{f}`"),
                    ),
                });
            }
        }
        walk.wave_number += fm.count + usize::from(m.derivative > 0);
    }
    walk.wave_number += integrand
        .weight
        .terms
        .iter()
        .map(|t| t.x_power as usize)
        .max()
        .unwrap_or(0)
        / 4;
    for n in &integrand.nested {
        validate(n, axes, ctx, depth + 1, walk)?;
    }
    Ok(())
}

/// Weight times mode factors at `xs` (cached tables when `grid` is given).
fn local(
    integrand: &Integrand,
    xs: &[f64],
    grid: Option<&CompositeGrid>,
    axes: &Axes<'_>,
    ctx: &KernelContext<'_>,
    abs: bool,
) -> Tab {
    let mut tab = Tab {
        dims: [1; AXES],
        np: xs.len(),
        data: xs
            .iter()
            .map(|&x| {
                let w = ctx.weight_unchecked(&integrand.weight, x);
                if abs { w.abs() } else { w }
            })
            .collect(),
    };
    for m in &integrand.modes {
        let table = ctx.mode_table(&m.field, m.derivative, xs, grid);
        let data = if abs {
            table.iter().map(|v| v.abs()).collect::<Vec<_>>()
        } else {
            table.as_slice().to_vec()
        };
        let mut dims = [1; AXES];
        dims[axis(m.index)] = axes.0[axis(m.index)].map_or(1, |a| a.1);
        tab = tab.mul_tab(Tab {
            dims,
            np: xs.len(),
            data,
        });
    }
    tab
}

/// The integrand's values at every node of `grid`, nested factors included.
fn on_grid(
    integrand: &Integrand,
    grid: &CompositeGrid,
    axes: &Axes<'_>,
    ctx: &KernelContext<'_>,
    abs: bool,
) -> Tab {
    let mut tab = local(integrand, grid.nodes(), Some(grid), axes, ctx, abs);
    for child in &integrand.nested {
        let mut inner = on_grid(child, grid, axes, ctx, abs);
        let np = inner.np.max(1);
        for chunk in inner.data.chunks_mut(np) {
            grid.cumulative_in_place(chunk);
        }
        tab = tab.mul_tab(inner);
    }
    tab
}

/// Totals `sum_p w_p tab[.., p]` per multi-index and the matching magnitude.
fn totals(tab: &Tab, grid: &CompositeGrid, abs_weights: bool) -> Tab {
    let mut data = Vec::with_capacity(tab.data.len() / tab.np.max(1));
    for chunk in tab.data.chunks(tab.np.max(1)) {
        data.push(if abs_weights {
            grid.weights()
                .iter()
                .zip(chunk)
                .map(|(w, v)| (w * v).abs())
                .sum()
        } else {
            grid.integrate_values(chunk)
        });
    }
    Tab {
        dims: tab.dims,
        np: 1,
        data,
    }
}

/// Integrand at the single point `at`, nested integrals over `0..at` on `grid`.
fn at_point(
    integrand: &Integrand,
    at: f64,
    grid: Option<&CompositeGrid>,
    axes: &Axes<'_>,
    ctx: &KernelContext<'_>,
    abs: bool,
) -> Tab {
    let mut tab = local(integrand, &[at], None, axes, ctx, abs);
    if let Some(grid) = grid {
        for child in &integrand.nested {
            let inner = on_grid(child, grid, axes, ctx, abs);
            let total = totals(&inner, grid, abs);
            tab = tab.mul_tab(total);
        }
    }
    tab
}

/// The full-size values of a table of single values, row-major over the
/// axes' counts (broadcast where the kernel does not depend on an index).
fn to_values(tab: &Tab, dims: [usize; AXES]) -> Vec<f64> {
    multi_indices(dims).map(|idx| tab.at(idx)[0]).collect()
}

/// A kernel's values over its indices, row-major: `dims[a]` is the count of
/// the field index `a` (`I`, `J`, `K`, `L`) runs over, 1 where it runs over
/// nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelTensor {
    /// Extent of each index `I`, `J`, `K`, `L`.
    pub dims: [usize; 4],
    /// Values, row-major (`L` fastest).
    pub data: Vec<f64>,
}

impl KernelTensor {
    /// The value at `(i, j, k, l)`.
    #[must_use]
    pub fn get(&self, idx: [usize; 4]) -> f64 {
        let mut b = 0;
        for a in 0..AXES {
            b = b * self.dims[a] + idx[a];
        }
        self.data[b]
    }
}

fn evaluate(
    kernel: &Kernel,
    fields: [Option<&str>; AXES],
    ctx: &KernelContext<'_>,
) -> Result<KernelTensor, AssembleError> {
    let count = |f: &str| {
        ctx.field(f)
            .map(|m| m.count)
            .ok_or_else(|| AssembleError::UnknownField {
                field: f.to_owned(),
            })
    };
    let mut axes = Axes([None; AXES]);
    for a in 0..AXES {
        axes.0[a] = fields[a].map(|f| count(f).map(|c| (f, c))).transpose()?;
    }
    let dims: [usize; AXES] = std::array::from_fn(|a| axes.0[a].map_or(1, |r| r.1));
    let len: usize = dims.iter().product();
    let mut walk = Walk {
        wave_number: 0,
        nested: false,
    };
    validate(&kernel.integrand, &axes, ctx, 0, &mut walk)?;
    if len == 0 {
        return Ok(KernelTensor {
            dims,
            data: Vec::new(),
        });
    }
    let options = *ctx.options();
    let mut start = panels_for_modes(walk.wave_number, &options);
    if walk.nested {
        // The spectral cumulative integral is an interpolation (degree
        // order - 1), not a Gauss sum: it needs finer panels.
        start *= 2;
    }
    let integrand = &kernel.integrand;
    let data = match &kernel.domain {
        Domain::Integral => {
            let c = converge::<AssembleError>(0.0, ctx.upper(), start, &options, |grid| {
                let tab = on_grid(integrand, grid, &axes, ctx, false);
                let value = totals(&tab, grid, false);
                // `int |integrand|` with the nested factors' signed values: a
                // magnitude that is zero only where the integrand vanishes
                // identically, so exact-zero entries never demand relative
                // accuracy (and it costs no second pass).
                let magnitude = totals(&tab, grid, true);
                let scale = magnitude.data.iter().copied().fold(0.0, f64::max);
                Ok((to_values(&value, dims), scale))
            })?;
            c.value
        }
        Domain::Point { at } => {
            let at = eval_constant_poly(at, &ctx.constants)?;
            if !at.is_finite() {
                return Err(AssembleError::InvalidDomain {
                    reason: format!("evaluation point {at} is not finite"),
                });
            }
            if walk.nested && at != 0.0 {
                converge::<AssembleError>(0.0, at, start, &options, |grid| {
                    let tab = at_point(integrand, at, Some(grid), &axes, ctx, false);
                    let magnitude = at_point(integrand, at, Some(grid), &axes, ctx, true);
                    let scale = magnitude.data.iter().copied().fold(0.0, f64::max);
                    Ok((to_values(&tab, dims), scale))
                })?
                .value
            } else if walk.nested {
                // Every nested integral over 0..0 vanishes.
                vec![0.0; len]
            } else {
                to_values(&at_point(integrand, at, None, &axes, ctx, false), dims)
            }
        }
    };
    Ok(KernelTensor { dims, data })
}

/// `rows x cols` column-major matrix from a tensor over `I` and `J` only.
fn matrix_of(t: &KernelTensor) -> DMatrix<f64> {
    DMatrix::from_row_slice(t.dims[0], t.dims[1], &t.data)
}

/// The numeric tensor of a term's kernel: index `I` over `row_field`, `J`,
/// `K`, `L` over the term's coordinate factors ([`crate::ir::Term::factors`])
/// in order; missing ones have extent 1.
///
/// # Errors
/// See [`AssembleError`].
pub fn kernel_tensor(
    kernel: &Kernel,
    row_field: Option<&str>,
    factor_fields: &[&str],
    ctx: &KernelContext<'_>,
) -> Result<KernelTensor, AssembleError> {
    if factor_fields.len() > AXES - 1 {
        return Err(AssembleError::TooManyCoordinates {
            count: factor_fields.len(),
        });
    }
    let mut fields = [None; AXES];
    fields[0] = row_field;
    for (a, f) in factor_fields.iter().enumerate() {
        fields[a + 1] = Some(*f);
    }
    evaluate(kernel, fields, ctx)
}

/// The numeric matrix of a term's kernel: `rows = count(row_field)` (index
/// `I`), `cols = count(col_field)` (index `J`), or a column vector when
/// `col_field` is `None` (forcing terms).
///
/// A kernel that does not depend on an index is broadcast along it.
///
/// # Errors
/// See [`AssembleError`].
pub fn kernel_matrix(
    kernel: &Kernel,
    row_field: &str,
    col_field: Option<&str>,
    ctx: &KernelContext<'_>,
) -> Result<DMatrix<f64>, AssembleError> {
    Ok(matrix_of(&evaluate(
        kernel,
        [Some(row_field), col_field, None, None],
        ctx,
    )?))
}

/// A kernel without mode indices, as a number.
///
/// # Errors
/// See [`AssembleError`]; a mode factor is an [`AssembleError::IndexMismatch`].
pub fn kernel_scalar(kernel: &Kernel, ctx: &KernelContext<'_>) -> Result<f64, AssembleError> {
    Ok(evaluate(kernel, [None; AXES], ctx)?.data[0])
}

/// An output term's kernel: `1 x 1` with no coordinate, `count_a x 1` with
/// one (index `I` runs over the first coordinate's field), `count_a x
/// count_b` with two (`J` over the second's).
///
/// # Errors
/// See [`AssembleError`].
pub fn output_term_matrix(
    term: &OutputTerm,
    ctx: &KernelContext<'_>,
) -> Result<DMatrix<f64>, AssembleError> {
    match term.coordinates.as_slice() {
        [] => Ok(matrix_of(&evaluate(&term.kernel, [None; AXES], ctx)?)),
        [a] => Ok(matrix_of(&evaluate(
            &term.kernel,
            [Some(&a.field), None, None, None],
            ctx,
        )?)),
        [a, b] => Ok(matrix_of(&evaluate(
            &term.kernel,
            [Some(&a.field), Some(&b.field), None, None],
            ctx,
        )?)),
        more => Err(AssembleError::TooManyCoordinates { count: more.len() }),
    }
}

/// An output term's kernel as a tensor: index `I` over the first coordinate's
/// field, `J`, `K`, `L` over the next ones (up to four coordinates: a
/// higher-order model's foreshortening).
///
/// # Errors
/// See [`AssembleError`].
pub fn output_term_tensor(
    term: &OutputTerm,
    ctx: &KernelContext<'_>,
) -> Result<KernelTensor, AssembleError> {
    if term.coordinates.len() > AXES {
        return Err(AssembleError::TooManyCoordinates {
            count: term.coordinates.len(),
        });
    }
    let mut fields = [None; AXES];
    for (a, c) in term.coordinates.iter().enumerate() {
        fields[a] = Some(c.field.as_str());
    }
    evaluate(&term.kernel, fields, ctx)
}
