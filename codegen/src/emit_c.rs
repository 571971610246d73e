//! C emission: a [`Specialized`] system to a C99 header and source (what
//! `kanegen export c` writes and the FMU is compiled from).
//!
//! # What the C contains
//!
//! The model is linear in the state `x = [q; qdot]`:
//! `dx/dt = A(t, u) x + b(t, u)`. The motion groups are those of the Rust
//! emitter (the crate's shared planning, `plan.rs`): `qdd = sum_g c_g(t, u) (A_g x + B_g)` with
//! `A_g = -M^-1 [K_g G_g]` and `B_g = M^-1 F_g`, computed once by
//! `PREFIX_init` for the constants it is given. Every physical matrix is a
//! sum of unit-body matrices `N_m` (emitted as `static const` data) times a
//! monomial in the constants (emitted as a C expression), the separation of
//! [`kanegen_runtime::generic::separate`]; when the kernels do not separate,
//! the scene's assembled matrices are emitted instead and
//! `PREFIX_CONSTANTS_TUNABLE` is 0. The scene's motion profiles are built in
//! (the table spline is the runtime's own, from its knots and slopes); a
//! signal of kind `input` is read from `u` (value, then rate). A scene's
//! modal damping ([`CDamping`]) joins the constant group's velocity matrix,
//! as `2 zeta sqrt(c_K c_M) N_C` (a square root of a monomial) when tunable.
//!
//! The C needs a C99 compiler and the C math library (`-lm`), nothing else:
//! it includes only `<math.h>`, `<string.h>` and `<stddef.h>` and never
//! allocates.

use crate::emit::EmitError;
use crate::plan::{Contribution, MotionGroup, MotionPlan, Slot, signal_vars};
use crate::scene::SignalClass;
use crate::specialize::{DroppedKind, Specialized, render_kernel};
use kanegen_runtime::generic::separate::{Part, Separated};
use kanegen_runtime::ir::SignalRef;
use kanegen_runtime::profile::Profile;
use std::collections::BTreeSet;
use std::fmt::Write as _;

/// Where a signal's value and rate come from in the C.
#[derive(Clone, Debug, PartialEq)]
pub enum CSignal {
    /// A motion profile, built in.
    Profile(Profile),
    /// Read from the input vector `u` (value, then rate).
    Input,
}

/// The modal damping of one field (a scene's `[damping]` ratio, see
/// [`crate::scene_file`]): `C_ff = coeff * sqrt(prod c^p) * matrix`, added
/// to the velocity matrix of the constant motion group at the field's
/// diagonal block. With tunable constants `matrix` is the damping on the
/// unit body and `under_sqrt` the product of the field's mass and stiffness
/// monomials (`C = 2 zeta sqrt(c_K c_M) N_C` when `M_ff = c_M N_M` and
/// `K_ff = c_K N_K`); baked, `under_sqrt` is empty and `matrix` is the
/// scene's `C_ff`.
#[derive(Clone, Debug, PartialEq)]
pub struct CDamping {
    /// The damped field (a kept field of the specialized system).
    pub field: String,
    /// The numeric coefficient.
    pub coeff: f64,
    /// Constants with their powers whose product's square root scales
    /// `matrix`.
    pub under_sqrt: Vec<(String, i32)>,
    /// `count x count`.
    pub matrix: kanegen_runtime::nalgebra::DMatrix<f64>,
}

/// Everything [`emit_c`] needs besides the specialized system.
#[derive(Clone, Debug)]
pub struct CExport<'a> {
    /// The specialized system.
    pub spec: &'a Specialized,
    /// Prefix of every symbol (a C identifier).
    pub prefix: &'a str,
    /// The scene file, for the header.
    pub scene_file: &'a str,
    /// The scene's value of each of the model's constants, in the order of
    /// `spec.system.constants`.
    pub constant_values: &'a [f64],
    /// The term and output matrices separated in the constants (or baked,
    /// one part each, when `not_tunable` says why).
    pub separated: &'a Separated,
    /// `Some(why)`: the matrices are the scene's, the constants not tunable.
    pub not_tunable: Option<String>,
    /// The modal damping of the damped fields (none: undamped).
    pub damping: &'a [CDamping],
    /// Each of the model's signals, in the order of `spec.system.signals`.
    pub signals: &'a [CSignal],
    /// The scene's initial state (`2 n` values).
    pub x0: &'a [f64],
}

/// The emitted files.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CSource {
    /// `PREFIX.h`.
    pub header: String,
    /// `PREFIX.c`.
    pub source: String,
}

/// A finite double as a C literal that reads back to the same value.
fn lit(v: f64) -> String {
    // `{:e}` is Rust's shortest round-trip form in exponent notation, which
    // C's strtod reads back exactly (`1e0`, `-3.5e-7`).
    if v == 0.0 {
        "0.0".into()
    } else {
        format!("{v:e}")
    }
}

fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for ch in s.chars() {
        match ch {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_ascii_graphic() || c == ' ' => out.push(c),
            c => {
                let _ = write!(out, "\\x{:02x}", u32::from(c) & 0xff);
            }
        }
    }
    out.push('"');
    out
}

/// `*/` would end a C comment.
fn comment(s: &str) -> String {
    s.replace("*/", "* /")
}

fn string_array(name: &str, items: &[String]) -> String {
    let body = if items.is_empty() {
        "    \"\" /* none: C has no empty arrays */".to_string()
    } else {
        items
            .iter()
            .map(|s| format!("    {}", c_string(s)))
            .collect::<Vec<_>>()
            .join(",\n")
    };
    format!("const char *const {name}[] = {{\n{body}\n}};\n")
}

fn double_array(decl: &str, items: &[f64]) -> String {
    let mut body = String::new();
    if items.is_empty() {
        body.push_str("    0.0 /* none: C has no empty arrays */");
    }
    for (k, chunk) in items.chunks(4).enumerate() {
        if k > 0 {
            body.push_str(",\n");
        }
        let xs: Vec<String> = chunk.iter().map(|v| lit(*v)).collect();
        let _ = write!(body, "    {}", xs.join(", "));
    }
    format!("{decl}[] = {{\n{body}\n}};\n")
}

/// The C expression of `coeff * prod c[k]^p` (`c` the constants array).
fn scale_expr(coeff: f64, part: &Part, names: &[String]) -> Result<String, String> {
    let mut num = Vec::new();
    let mut den = Vec::new();
    for (name, p) in &part.constants {
        let k = names.iter().position(|n| n == name).ok_or_else(|| {
            format!("a kernel names the constant `{name}`, which the model lacks")
        })?;
        let f = format!("c[{k}]");
        for _ in 0..p.unsigned_abs() {
            if *p > 0 {
                num.push(f.clone());
            } else {
                den.push(f.clone());
            }
        }
    }
    let mut e = lit(coeff);
    for f in num {
        e.push_str(" * ");
        e.push_str(&f);
    }
    if !den.is_empty() {
        let _ = write!(e, " / ({})", den.join(" * "));
    }
    Ok(e)
}

/// Emitted data and `PREFIX_add` calls of one set of contributions.
struct Init<'a> {
    prefix: &'a str,
    names: &'a [String],
    separated: &'a Separated,
    data: String,
    count: usize,
    model: String,
    /// Emitted matrices by their bits, so that equal ones are stored once.
    seen: std::collections::BTreeMap<Vec<u64>, String>,
}

impl Init<'_> {
    /// Statements adding `coeff * term(e, t)` into `dst` (leading dimension
    /// `ld`) at `(r0, c0)`.
    fn term(
        &mut self,
        c: &Contribution,
        dst: &str,
        ld: usize,
        r0: usize,
        c0: usize,
    ) -> Result<String, EmitError> {
        let st = self
            .separated
            .terms
            .iter()
            .find(|s| s.equation == c.e && s.term == c.t)
            .ok_or_else(|| EmitError::KernelValue {
                model: self.model.clone(),
                what: c.what.clone(),
                message: "no numeric matrix was supplied for this term".into(),
            })?;
        let parts = st.parts.clone();
        let mut out = format!("    /* {} */\n", comment(&c.what));
        for p in &parts {
            out.push_str(&self.part(p, c.coeff, &c.what, dst, ld, r0, c0)?);
        }
        Ok(out)
    }

    /// Statements adding a field's modal damping into `dst` at `(r0, c0)`:
    /// `coeff * sqrt(prod c^p) * matrix` (one part, its scale a root).
    fn damping(
        &mut self,
        d: &CDamping,
        dst: &str,
        ld: usize,
        r0: usize,
        c0: usize,
    ) -> Result<String, EmitError> {
        let what = format!("modal damping of `{}`", d.field);
        let under = Part {
            coeff: 1.0,
            constants: d.under_sqrt.clone(),
            matrix: d.matrix.clone(),
        };
        let scale = if d.under_sqrt.is_empty() {
            lit(d.coeff)
        } else {
            let root =
                scale_expr(1.0, &under, self.names).map_err(|message| EmitError::KernelValue {
                    model: self.model.clone(),
                    what: what.clone(),
                    message,
                })?;
            format!("{} * sqrt({root})", lit(d.coeff))
        };
        let code = self.part_scaled(&under, &scale, &what, dst, ld, r0, c0)?;
        Ok(format!("    /* {} */\n{code}", comment(&what)))
    }

    /// [`Init::part_scaled`] with the part's own scale times `coeff`.
    #[allow(clippy::too_many_arguments)]
    fn part(
        &mut self,
        p: &Part,
        coeff: f64,
        what: &str,
        dst: &str,
        ld: usize,
        r0: usize,
        c0: usize,
    ) -> Result<String, EmitError> {
        let scale = scale_expr(coeff * p.coeff, p, self.names).map_err(|message| {
            EmitError::KernelValue {
                model: self.model.clone(),
                what: what.into(),
                message,
            }
        })?;
        self.part_scaled(p, &scale, what, dst, ld, r0, c0)
    }

    /// The statement adding `scale * p.matrix` (the C expression `scale`)
    /// into `dst`, the matrix stored once as data.
    #[allow(clippy::too_many_arguments)]
    fn part_scaled(
        &mut self,
        p: &Part,
        scale: &str,
        what: &str,
        dst: &str,
        ld: usize,
        r0: usize,
        c0: usize,
    ) -> Result<String, EmitError> {
        let (rows, cols) = p.matrix.shape();
        let mut v = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                let x = p.matrix[(i, j)];
                if !x.is_finite() {
                    return Err(EmitError::KernelValue {
                        model: self.model.clone(),
                        what: what.into(),
                        message: format!("entry ({i}, {j}) is {x}"),
                    });
                }
                v.push(x);
            }
        }
        if v.iter().all(|x| *x == 0.0) {
            return Ok(String::new());
        }
        let key: Vec<u64> = v.iter().map(|x| x.to_bits()).collect();
        let name = if let Some(name) = self.seen.get(&key) {
            name.clone()
        } else {
            let name = format!("{}_n{}", self.prefix, self.count);
            self.count += 1;
            self.data
                .push_str(&double_array(&format!("static const double {name}"), &v));
            self.seen.insert(key, name.clone());
            name
        };
        Ok(format!(
            "    {}_add({dst}, {ld}, {r0}, {c0}, {rows}, {cols}, {scale}, {name});\n",
            self.prefix
        ))
    }
}

/// One live motion group, as the C uses it.
struct CGroup<'p> {
    group: &'p MotionGroup,
    /// Index into `m->a` if the group has `K` or `G`.
    a: Option<usize>,
    /// Index into `m->b` if it has `F`.
    b: Option<usize>,
    /// Columns of `A_g` that can be nonzero.
    cols: (usize, usize),
    label: String,
}

/// Check that a prefix is a C identifier (and not a reserved one).
///
/// # Errors
/// What is wrong with it.
pub fn check_prefix(prefix: &str) -> Result<(), String> {
    let Some(first) = prefix.chars().next() else {
        return Err("the prefix is empty; it must be a C identifier".into());
    };
    if !(first.is_ascii_alphabetic() || first == '_') {
        return Err(format!(
            "the prefix `{prefix}` must start with a letter or `_` to be a C identifier"
        ));
    }
    if let Some(bad) = prefix
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return Err(format!(
            "the prefix `{prefix}` contains `{bad}`; a C identifier has only letters, digits and `_`"
        ));
    }
    if prefix.starts_with("__")
        || (prefix.starts_with('_') && prefix[1..].starts_with(|c: char| c.is_ascii_uppercase()))
    {
        return Err(format!(
            "the prefix `{prefix}` is reserved in C (it starts with `__` or `_` and a capital)"
        ));
    }
    Ok(())
}

/// The C value/rate code of one signal (statements setting `*v` and `*r`).
fn signal_body(
    sig: &CSignal,
    input: Option<usize>,
    prefix: &str,
    k: usize,
    data: &mut String,
) -> String {
    const PI: &str = "3.141592653589793";
    match sig {
        CSignal::Input => {
            let i = input.unwrap_or(0);
            format!("    *v = u[{}];\n    *r = u[{}];\n", 2 * i, 2 * i + 1)
        }
        CSignal::Profile(p) => match p {
            Profile::Zero => "    (void)t;\n    *v = 0.0;\n    *r = 0.0;\n".into(),
            Profile::Constant { value } => {
                format!("    (void)t;\n    *v = {};\n    *r = 0.0;\n", lit(*value))
            }
            Profile::Ramp { rate, initial } => format!(
                "    *v = {} + {} * t;\n    *r = {};\n",
                lit(*initial),
                lit(*rate),
                lit(*rate)
            ),
            Profile::SpinUp {
                final_value,
                ramp_time,
            } => {
                let (w, ts) = (lit(*final_value), lit(*ramp_time));
                if *ramp_time > 0.0 && ramp_time.is_finite() {
                    format!(
                        "    if (t < 0.0) {{\n        *v = 0.0;\n        *r = 0.0;\n    }} else if (t >= {ts}) {{\n        *v = {w};\n        *r = 0.0;\n    }} else {{\n        double s = t / {ts};\n        *v = {w} * (s - sin(2.0 * {PI} * s) / (2.0 * {PI}));\n        *r = {w} / {ts} * (1.0 - cos(2.0 * {PI} * t / {ts}));\n    }}\n"
                    )
                } else {
                    format!("    *v = t < 0.0 ? 0.0 : {w};\n    *r = 0.0;\n")
                }
            }
            Profile::OneMinusCos {
                amplitude,
                frequency,
            } => {
                let (a, f) = (lit(*amplitude), lit(*frequency));
                format!(
                    "    *v = {a} * (1.0 - cos({f} * t));\n    *r = {a} * {f} * sin({f} * t);\n"
                )
            }
            Profile::Sine {
                amplitude,
                frequency,
                phase,
            } => {
                let (a, f, ph) = (lit(*amplitude), lit(*frequency), lit(*phase));
                format!(
                    "    *v = {a} * sin({f} * t + {ph});\n    *r = {a} * {f} * cos({f} * t + {ph});\n"
                )
            }
            Profile::Table(table) => {
                let n = table.times().len();
                let base = format!("{prefix}_table{k}");
                data.push_str(&double_array(
                    &format!("static const double {base}_t"),
                    table.times(),
                ));
                data.push_str(&double_array(
                    &format!("static const double {base}_v"),
                    table.values(),
                ));
                data.push_str(&double_array(
                    &format!("static const double {base}_s"),
                    table.slopes(),
                ));
                format!(
                    "    /* The runtime's cubic spline (not-a-knot), one Hermite piece per
       interval from the knots' values and slopes; the end values (and a zero
       rate) outside the table. */
    size_t lo = 0, hi = {n}, i;
    double h, s, s2, s3, y0, y1, m0, m1;
    if (!(t >= {base}_t[0] && t <= {base}_t[{last}])) {{
        *v = t < {base}_t[0] ? {base}_v[0] : {base}_v[{last}];
        *r = 0.0;
        return;
    }}
    /* The first knot after t (a partition point), then its interval. */
    while (lo < hi) {{
        size_t mid = lo + (hi - lo) / 2;
        if ({base}_t[mid] <= t) {{
            lo = mid + 1;
        }} else {{
            hi = mid;
        }}
    }}
    i = lo == 0 ? 0 : lo - 1;
    if (i > {n2}) {{
        i = {n2};
    }}
    h = {base}_t[i + 1] - {base}_t[i];
    s = (t - {base}_t[i]) / h;
    y0 = {base}_v[i];
    y1 = {base}_v[i + 1];
    m0 = {base}_s[i] * h;
    m1 = {base}_s[i + 1] * h;
    s2 = s * s;
    s3 = s2 * s;
    *v = (2.0 * s3 - 3.0 * s2 + 1.0) * y0 + (s3 - 2.0 * s2 + s) * m0
        + (-2.0 * s3 + 3.0 * s2) * y1 + (s3 - s2) * m1;
    *r = ((6.0 * s2 - 6.0 * s) * y0 + (3.0 * s2 - 4.0 * s + 1.0) * m0
        + (-6.0 * s2 + 6.0 * s) * y1 + (3.0 * s2 - 2.0 * s) * m1) / h;
",
                    last = n - 1,
                    n2 = n.saturating_sub(2)
                )
            }
        },
    }
}

/// The names of the state `x = [q; qdot]` for fields with these mode
/// counts, in order: `u2[0]`, `u2[1]`, ..., then `der(u2[0])`, ... (mode
/// indices from zero, FMI's `der(...)` for the rates). Every exporter (the
/// C, the FMU built from it, the state-space JSON) names the state with this
/// one function, so that they agree.
#[must_use]
pub fn state_names<'a>(fields: impl IntoIterator<Item = (&'a str, usize)>) -> Vec<String> {
    let q: Vec<String> = fields
        .into_iter()
        .flat_map(|(f, count)| (0..count).map(move |k| format!("{f}[{k}]")))
        .collect();
    let rates: Vec<String> = q.iter().map(|name| format!("der({name})")).collect();
    q.into_iter().chain(rates).collect()
}

/// The names of the input vector `u` for the model's signals at positions
/// `inputs` (of `signals`, the order of `DerivedSystem::signals`): for each,
/// its value, then its rate (`w3`, `dw3`, ...), as every exporter orders
/// them.
#[must_use]
pub fn input_names(signals: &[String], inputs: &[usize]) -> Vec<String> {
    inputs
        .iter()
        .flat_map(|&k| {
            let k = u8::try_from(k).unwrap_or(u8::MAX);
            [0, 1].map(|derivative| {
                crate::specialize::signal_name(
                    signals,
                    &SignalRef {
                        signal: k,
                        derivative,
                    },
                )
            })
        })
        .collect()
}

/// Emit the header and source of a specialized system.
///
/// # Errors
/// A bad prefix ([`EmitError::BadIdentifier`]), an empty system, a mass
/// term with a motion factor, an unsupported derivative order, a missing or
/// non-finite matrix.
#[allow(clippy::too_many_lines)]
pub fn emit_c(x: &CExport<'_>) -> Result<CSource, EmitError> {
    let spec = x.spec;
    let sys = &spec.system;
    let model = sys.model.clone();
    let pf = x.prefix;
    check_prefix(pf).map_err(|what| EmitError::BadIdentifier {
        name: pf.into(),
        what,
    })?;
    let up = pf.to_uppercase();
    if !sys.free_speeds.is_empty() {
        return Err(EmitError::FreeSpeeds {
            model,
            speeds: kanegen_runtime::ir::free_speed_names(sys).join(", "),
        });
    }
    let plan = MotionPlan::new(spec)?;
    if let Some(p) = plan.products.first() {
        // The C export is linear for now: a higher-order model's products
        // of coordinates have no place in its `A_g x + B_g` form.
        return Err(EmitError::ProductTerms {
            model,
            order: sys.order,
            term: p.what.clone(),
            reason: "the C export supports linear (order-1) models only; \
                     use the Rust kernels (build.rs) or the generic path for this model"
                .into(),
        });
    }
    let (n, ns) = (plan.n, 2 * plan.n);
    let vars = signal_vars(sys);
    let names = &sys.constants;
    if x.constant_values.len() != names.len()
        || x.signals.len() != sys.signals.len()
        || x.x0.len() != ns
    {
        return Err(EmitError::KernelValue {
            model,
            what: "the export's inputs".into(),
            message: format!(
                "expected {} constant values, {} signals and {ns} initial values, got {}, {} and {}",
                names.len(),
                sys.signals.len(),
                x.constant_values.len(),
                x.signals.len(),
                x.x0.len()
            ),
        });
    }

    // ---- names ---------------------------------------------------------------
    let state_names = state_names(
        sys.fields
            .iter()
            .map(|f| f.name.as_str())
            .zip(plan.counts.iter().copied()),
    );
    let mut input_index = vec![None; sys.signals.len()];
    let mut inputs = Vec::new();
    for (k, s) in x.signals.iter().enumerate() {
        if *s == CSignal::Input {
            input_index[k] = Some(inputs.len());
            inputs.push(k);
        }
    }
    let input_names = input_names(&sys.signals, &inputs);
    let output_names: Vec<String> = sys.outputs.iter().map(|o| o.name.clone()).collect();
    let no = output_names.len();
    let nu = input_names.len();
    let nc = names.len();

    // ---- groups --------------------------------------------------------------
    let mut groups = Vec::new();
    let (mut na, mut nb) = (0, 0);
    for g in &plan.groups {
        let constant_group = g.poly.len() == 1 && g.poly[0].0.is_empty();
        let (hk, hg, hf) = (
            MotionPlan::has(g, Slot::K),
            // The modal damping joins the constant group's velocity matrix.
            MotionPlan::has(g, Slot::G) || (constant_group && !x.damping.is_empty()),
            MotionPlan::has(g, Slot::F),
        );
        if !(hk || hg || hf) {
            continue;
        }
        for c in g.slots.values().flatten() {
            if !c.params.is_empty() {
                return Err(EmitError::KernelValue {
                    model,
                    what: c.what.clone(),
                    message: "a constant signal without a value (a run-time parameter) cannot be exported to C".into(),
                });
            }
        }
        let a = (hk || hg).then(|| {
            na += 1;
            na - 1
        });
        let b = hf.then(|| {
            nb += 1;
            nb - 1
        });
        let cols = (if hk { 0 } else { n }, if hg { ns } else { n });
        let label = render_poly(&g.poly, &sys.signals);
        groups.push(CGroup {
            group: g,
            a,
            b,
            cols,
            label,
        });
    }
    if !x.damping.is_empty()
        && !groups
            .iter()
            .any(|g| g.a.is_some() && g.group.poly.len() == 1 && g.group.poly[0].0.is_empty())
    {
        return Err(EmitError::KernelValue {
            model,
            what: "the modal damping".into(),
            message: "the system has no constant motion group to carry it".into(),
        });
    }
    let time_invariant = groups
        .iter()
        .all(|g| g.group.poly.len() == 1 && g.group.poly[0].0.is_empty());
    let mut used: BTreeSet<(u8, u8)> = BTreeSet::new();
    for g in &groups {
        for (f, _) in &g.group.poly {
            for (s, _) in f {
                used.insert((s.signal, s.derivative));
            }
        }
    }
    let used_signals: BTreeSet<u8> = used.iter().map(|(s, _)| *s).collect();

    // ---- init ----------------------------------------------------------------
    let mut init = Init {
        prefix: pf,
        names,
        separated: x.separated,
        data: String::new(),
        count: 0,
        model: model.clone(),
        seen: std::collections::BTreeMap::new(),
    };
    let mut mass_code = String::new();
    for c in &plan.mass {
        let (r0, c0) = (plan.offsets[c.row], c.col.map_or(0, |k| plan.offsets[k]));
        mass_code.push_str(&init.term(c, "mass", n, r0, c0)?);
    }
    let mut group_code = String::new();
    for g in &groups {
        let _ = writeln!(
            group_code,
            "    /* ---- group `{}` ---- */",
            comment(&g.label)
        );
        if let Some(ai) = g.a {
            group_code.push_str("    memset(work, 0, sizeof work);\n");
            for (slot, off) in [(Slot::K, 0), (Slot::G, n)] {
                for c in g.group.slots.get(&slot).into_iter().flatten() {
                    let (r0, c0) = (
                        plan.offsets[c.row],
                        off + c.col.map_or(0, |k| plan.offsets[k]),
                    );
                    group_code.push_str(&init.term(c, "work", ns, r0, c0)?);
                }
            }
            if g.group.poly.len() == 1 && g.group.poly[0].0.is_empty() {
                for d in x.damping {
                    let Some(f) = sys.fields.iter().position(|f| f.name == d.field) else {
                        return Err(EmitError::KernelValue {
                            model,
                            what: format!("the modal damping of `{}`", d.field),
                            message: "the field is not kept".into(),
                        });
                    };
                    let r0 = plan.offsets[f];
                    group_code.push_str(&init.damping(d, "work", ns, r0, n + r0)?);
                }
            }
            let _ = writeln!(
                group_code,
                "    {pf}_solve(lu, piv, work, {ns});\n    for (i = 0; i < {n}; ++i) {{\n        for (j = 0; j < {ns}; ++j) {{\n            m->a[{ai}][i][j] = -work[i * {ns} + j];\n        }}\n    }}"
            );
        }
        if let Some(bi) = g.b {
            group_code.push_str("    memset(work, 0, sizeof work);\n");
            for c in g.group.slots.get(&Slot::F).into_iter().flatten() {
                let r0 = plan.offsets[c.row];
                group_code.push_str(&init.term(c, "work", 1, r0, 0)?);
            }
            let _ = writeln!(
                group_code,
                "    {pf}_solve(lu, piv, work, 1);\n    for (i = 0; i < {n}; ++i) {{\n        m->b[{bi}][i] = work[i];\n    }}"
            );
        }
    }
    // Outputs: constant, linear (over the state), quadratic (over q).
    let mut out_code = String::new();
    let mut quadratic_outputs = BTreeSet::new();
    let mut linear_outputs = BTreeSet::new();
    let mut constant_outputs = BTreeSet::new();
    let field_index = |name: &str| sys.fields.iter().position(|f| f.name == name);
    for (o, output) in sys.outputs.iter().enumerate() {
        for (t, term) in output.terms.iter().enumerate() {
            let what = format!("output `{}`: {}", output.name, render_kernel(&term.kernel));
            let Some(so) = x
                .separated
                .outputs
                .iter()
                .find(|s| s.output == o && s.term == t)
            else {
                return Err(EmitError::KernelValue {
                    model,
                    what,
                    message: "no numeric matrix was supplied for this output term".into(),
                });
            };
            let offset = |c: &kanegen_runtime::ir::CoordRef| -> Result<usize, EmitError> {
                let f = field_index(&c.field).ok_or_else(|| EmitError::KernelValue {
                    model: model.clone(),
                    what: what.clone(),
                    message: format!("field `{}` is not kept", c.field),
                })?;
                if c.order > 1 {
                    return Err(EmitError::UnsupportedOrder {
                        model: model.clone(),
                        what: what.clone(),
                        order: c.order,
                    });
                }
                Ok(usize::from(c.order) * n + plan.offsets[f])
            };
            let _ = writeln!(out_code, "    /* {} */", comment(&what));
            match term.coordinates.as_slice() {
                [] => {
                    constant_outputs.insert(o);
                    for p in &so.parts {
                        out_code.push_str(&init.part(
                            p,
                            1.0,
                            &what,
                            &format!("&m->out_c[{o}]"),
                            1,
                            0,
                            0,
                        )?);
                    }
                }
                [a] => {
                    linear_outputs.insert(o);
                    let r0 = offset(a)?;
                    // An `count x 1` matrix added as a row: leading dimension 1
                    // over rows, so entry i lands at `out_l[o][r0 + i]`.
                    for p in &so.parts {
                        out_code.push_str(&init.part(
                            p,
                            1.0,
                            &what,
                            &format!("&m->out_l[{o}][0]"),
                            1,
                            r0,
                            0,
                        )?);
                    }
                }
                [a, b] => {
                    if a.order != 0 || b.order != 0 {
                        return Err(EmitError::UnsupportedOrder {
                            model,
                            what,
                            order: a.order.max(b.order),
                        });
                    }
                    quadratic_outputs.insert(o);
                    let (r0, c0) = (offset(a)?, offset(b)?);
                    for p in &so.parts {
                        out_code.push_str(&init.part(
                            p,
                            1.0,
                            &what,
                            &format!("&m->out_q[{o}][0][0]"),
                            n,
                            r0,
                            c0,
                        )?);
                    }
                }
                _ => {
                    return Err(EmitError::UnsupportedOrder {
                        model,
                        what,
                        order: 3,
                    });
                }
            }
        }
    }

    // ---- header ----------------------------------------------------------------
    let version = env!("CARGO_PKG_VERSION");
    let count = |k: DroppedKind| spec.dropped.iter().filter(|d| d.kind == k).count();
    let fields_doc: Vec<String> = sys
        .fields
        .iter()
        .zip(&plan.counts)
        .zip(&plan.offsets)
        .map(|((f, c), o)| {
            format!(
                "     {}: {c} {} mode(s), q[{o}..{}]",
                f.name,
                f.family,
                o + c
            )
        })
        .collect();
    let groups_doc: Vec<String> = groups
        .iter()
        .map(|g| {
            let mut s: Vec<&str> = Vec::new();
            if MotionPlan::has(g.group, Slot::K) {
                s.push("K");
            }
            if MotionPlan::has(g.group, Slot::G) {
                s.push("G");
            }
            if MotionPlan::has(g.group, Slot::F) {
                s.push("F");
            }
            format!("     {} ({})", comment(&g.label), s.join(", "))
        })
        .collect();
    let signals_doc: Vec<String> = sys
        .signals
        .iter()
        .enumerate()
        .map(|(k, s)| {
            let how = match (&x.signals[k], spec.signal_classes.get(k)) {
                (CSignal::Input, _) => format!(
                    "input: u[{}] (value), u[{}] (rate)",
                    2 * input_index[k].unwrap_or(0),
                    2 * input_index[k].unwrap_or(0) + 1
                ),
                (_, Some(SignalClass::Zero)) => "zero".into(),
                (_, Some(SignalClass::Constant(Some(v)))) => format!("constant {v:?}, folded"),
                (CSignal::Profile(p), _) => format!("built in: {}", profile_label(p)),
            };
            format!("     {s}: {how}")
        })
        .collect();
    let tunable_doc = match &x.not_tunable {
        None => "The constants are tunable: PREFIX_init assembles the matrices for any\n   constant values (each kernel is a sum of unit-body matrices times a\n   monomial in the constants).".to_string(),
        Some(why) => format!(
            "The constants are NOT tunable: {}.\n   The matrices are the scene's; PREFIX_init checks the constants are finite\n   and otherwise ignores them.",
            comment(why)
        ),
    }
    .replace("PREFIX", pf);
    let header = format!(
        "/* @generated by kanegen {version} (export c) from {scene}, model {model_name}. Do not edit. */
/*
   The scene's specialized kernel, linear in the state x = [q; qdot]:
     dx/dt = A(t, u) x + b(t, u),
     qdd = sum_g c_g(t, u) (A_g x + B_g),  A_g = -M^-1 [K_g G_g],  B_g = M^-1 F_g.
   State layout ({ns} states): x[0..{n}] = q, x[{n}..{ns}] = qdot; q concatenates
{fields}
   Motion groups c_g (and the physical matrices they multiply):
{groups}
   Signals:
{signals}
   The specialization dropped {dropped} item(s), as `kanegen audit --scene` lists
   them: {terms} term(s), {monos} motion monomial(s), {fields_dropped} field(s),
   {outs} output(s), {oterms} output term(s).
   {tunable}
   Needs: a C99 compiler and the C math library (-lm); no allocation.
*/
#ifndef {up}_H
#define {up}_H

#ifdef __cplusplus
extern \"C\" {{
#endif

#define {up}_N_STATES {ns} /* x = [q; qdot] */
#define {up}_N_OUTPUTS {no}
#define {up}_N_CONSTANTS {nc} /* the model's constants */
#define {up}_N_INPUTS {nu} /* for each signal of kind \"input\": its value, then its rate */
#define {up}_TIME_INVARIANT {ti} /* 1: A and b do not depend on t (u may still enter) */
#define {up}_CONSTANTS_TUNABLE {tun}

extern const char *const {pf}_state_names[];
extern const char *const {pf}_output_names[];
extern const char *const {pf}_constant_names[];
extern const double {pf}_constant_values[]; /* the scene's values */
extern const char *const {pf}_input_names[];
extern const double {pf}_x0[]; /* the scene's initial state */

/* The assembled matrices; fixed-size arrays only. */
typedef struct {pf}_model {{
    double constants[{ncd}]; /* the values it was assembled with */
{members}}} {pf}_model;

/* Assemble the matrices for these constants ({up}_N_CONSTANTS values, in the
   order of {pf}_constant_names). Returns 0, 1 if a value is not finite, 2 if
   the mass matrix is singular. Cheap enough to call again whenever a constant
   changes. */
int {pf}_init({pf}_model *m, const double *constants);
/* dx = f(t, x, u); u may be NULL when {up}_N_INPUTS == 0. */
void {pf}_rhs(const {pf}_model *m, double t, const double *x, const double *u, double *dx);
/* d(dx)/dx, row-major N x N (the system is linear in x, so x is not needed). */
void {pf}_jacobian(const {pf}_model *m, double t, const double *u, double *jac);
/* The outputs y ({up}_N_OUTPUTS values). */
void {pf}_outputs(const {pf}_model *m, double t, const double *x, const double *u, double *y);

#ifdef __cplusplus
}}
#endif

#endif /* {up}_H */
",
        scene = comment(x.scene_file),
        model_name = comment(&model),
        fields = fields_doc.join("\n"),
        groups = groups_doc.join("\n"),
        signals = signals_doc.join("\n"),
        dropped = spec.dropped.len(),
        terms = count(DroppedKind::Term),
        monos = count(DroppedKind::Monomial),
        fields_dropped = count(DroppedKind::Field),
        outs = count(DroppedKind::Output),
        oterms = count(DroppedKind::OutputTerm),
        tunable = tunable_doc,
        ti = u8::from(time_invariant),
        tun = u8::from(x.not_tunable.is_none()),
        ncd = nc.max(1),
        members = {
            let mut m = String::new();
            if na > 0 {
                let _ = writeln!(m, "    double a[{na}][{n}][{ns}]; /* A_g = -M^-1 [K_g G_g] */");
            }
            if nb > 0 {
                let _ = writeln!(m, "    double b[{nb}][{n}]; /* B_g = M^-1 F_g */");
            }
            if !constant_outputs.is_empty() {
                let _ = writeln!(m, "    double out_c[{no}]; /* outputs: constant part */");
            }
            if !linear_outputs.is_empty() {
                let _ = writeln!(m, "    double out_l[{no}][{ns}]; /* outputs: linear in x */");
            }
            if !quadratic_outputs.is_empty() {
                let _ = writeln!(m, "    double out_q[{no}][{n}][{n}]; /* outputs: quadratic in q */");
            }
            m
        },
    );

    // ---- source ----------------------------------------------------------------
    let mut src = format!(
        "/* @generated by kanegen {version} (export c) from {scene}, model {model_name}. Do not edit. */
#include \"{pf}.h\"

#include <math.h>
#include <stddef.h>
#include <string.h>

",
        scene = comment(x.scene_file),
        model_name = comment(&model),
    );
    src.push_str(&string_array(&format!("{pf}_state_names"), &state_names));
    src.push_str(&string_array(&format!("{pf}_output_names"), &output_names));
    src.push_str(&string_array(&format!("{pf}_constant_names"), names));
    src.push_str(&double_array(
        &format!("const double {pf}_constant_values"),
        x.constant_values,
    ));
    src.push_str(&string_array(&format!("{pf}_input_names"), &input_names));
    src.push_str(&double_array(&format!("const double {pf}_x0"), x.x0));
    src.push_str("\n/* Unit-body kernel matrices (row-major), scaled by monomials in the constants in init. */\n");
    src.push_str(&init.data);
    let _ = write!(
        src,
        "
/* dst[(r0 + i) * ld + c0 + j] += s * src[i * cols + j] */
static void {pf}_add(double *dst, size_t ld, size_t r0, size_t c0, size_t rows, size_t cols,
                     double s, const double *src)
{{
    size_t i, j;
    for (i = 0; i < rows; ++i) {{
        for (j = 0; j < cols; ++j) {{
            dst[(r0 + i) * ld + c0 + j] += s * src[i * cols + j];
        }}
    }}
}}

/* LU factorization with partial pivoting of the {n} x {n} matrix a (in place),
   written by hand because the exported C has no dependencies (no LAPACK).
   Returns nonzero if a pivot is zero or below 1e-14 of the largest entry. */
static int {pf}_lu(double *a, size_t *piv)
{{
    size_t i, j, k, p;
    double scale = 0.0;
    for (i = 0; i < {n} * {n}; ++i) {{
        if (!(fabs(a[i]) <= scale)) {{
            scale = fabs(a[i]);
        }}
    }}
    if (!(scale > 0.0) || !isfinite(scale)) {{
        return 1;
    }}
    for (k = 0; k < {n}; ++k) {{
        p = k;
        for (i = k + 1; i < {n}; ++i) {{
            if (fabs(a[i * {n} + k]) > fabs(a[p * {n} + k])) {{
                p = i;
            }}
        }}
        if (!(fabs(a[p * {n} + k]) > scale * 1e-14)) {{
            return 1;
        }}
        piv[k] = p;
        if (p != k) {{
            for (j = 0; j < {n}; ++j) {{
                double tmp = a[k * {n} + j];
                a[k * {n} + j] = a[p * {n} + j];
                a[p * {n} + j] = tmp;
            }}
        }}
        for (i = k + 1; i < {n}; ++i) {{
            double f = a[i * {n} + k] / a[k * {n} + k];
            a[i * {n} + k] = f;
            for (j = k + 1; j < {n}; ++j) {{
                a[i * {n} + j] -= f * a[k * {n} + j];
            }}
        }}
    }}
    return 0;
}}

/* b = M^-1 b for the {n} x cols row-major b, with the factors of {pf}_lu. */
static void {pf}_solve(const double *lu, const size_t *piv, double *b, size_t cols)
{{
    size_t i, j, k;
    for (k = 0; k < {n}; ++k) {{
        if (piv[k] != k) {{
            for (j = 0; j < cols; ++j) {{
                double tmp = b[k * cols + j];
                b[k * cols + j] = b[piv[k] * cols + j];
                b[piv[k] * cols + j] = tmp;
            }}
        }}
    }}
    for (j = 0; j < cols; ++j) {{
        for (i = 1; i < {n}; ++i) {{
            double s = b[i * cols + j];
            for (k = 0; k < i; ++k) {{
                s -= lu[i * {n} + k] * b[k * cols + j];
            }}
            b[i * cols + j] = s;
        }}
        for (i = {n}; i-- > 0;) {{
            double s = b[i * cols + j];
            for (k = i + 1; k < {n}; ++k) {{
                s -= lu[i * {n} + k] * b[k * cols + j];
            }}
            b[i * cols + j] = s / lu[i * {n} + i];
        }}
    }}
}}
"
    );
    // Signals.
    let mut sig_data = String::new();
    let mut sig_fns = String::new();
    for k in &used_signals {
        let k = usize::from(*k);
        let body = signal_body(&x.signals[k], input_index[k], pf, k, &mut sig_data);
        let uses_u = x.signals[k] == CSignal::Input;
        let _ = write!(
            sig_fns,
            "
/* Signal `{name}`: value *v and rate *r at time t. */
static void {pf}_signal_{var}(double t, const double *u, double *v, double *r)
{{
{unused}{body}}}
",
            name = sys.signals[k],
            var = vars[k][0],
            unused = if uses_u {
                "    (void)t;\n"
            } else {
                "    (void)u;\n"
            },
        );
    }
    src.push_str(&sig_data);
    src.push_str(&sig_fns);

    // init
    let uses_c = x.not_tunable.is_none() && nc > 0;
    let _ = write!(
        src,
        "
int {pf}_init({pf}_model *m, const double *constants)
{{
    double mass[{n} * {n}];
    double lu[{n} * {n}];
    double work[{n} * {ns}];
    size_t piv[{n}];
    size_t i, j;
    const double *c = constants;
    (void)i;
    (void)j;
    (void)work;
    (void){pf}_solve;
    memset(m, 0, sizeof *m);
    for (i = 0; i < {nc}; ++i) {{
        if (!isfinite(c[i])) {{
            return 1;
        }}
        m->constants[i] = c[i];
    }}
{unused_c}    memset(mass, 0, sizeof mass);
{mass_code}    memcpy(lu, mass, sizeof mass);
    if ({pf}_lu(lu, piv) != 0) {{
        return 2;
    }}
{group_code}{out_code}    return 0;
}}
",
        unused_c = if uses_c { "" } else { "    (void)c;\n" },
    );

    // Motion prelude of rhs (every group) and jacobian (groups with A_g).
    let prelude = |only_a: bool| -> String {
        let live: Vec<usize> = (0..groups.len())
            .filter(|k| !only_a || groups[*k].a.is_some())
            .collect();
        let mut used: BTreeSet<(u8, u8)> = BTreeSet::new();
        for k in &live {
            for (f, _) in &groups[*k].group.poly {
                for (s, _) in f {
                    used.insert((s.signal, s.derivative));
                }
            }
        }
        let used_signals: BTreeSet<u8> = used.iter().map(|(s, _)| *s).collect();
        let mut prelude = String::new();
        if used.is_empty() {
            prelude.push_str("    (void)t;\n    (void)u;\n");
        } else {
            let decl: Vec<String> = used_signals
                .iter()
                .map(|k| {
                    let k = usize::from(*k);
                    format!("{}, {}", vars[k][0], vars[k][1])
                })
                .collect();
            let _ = writeln!(prelude, "    double {};", decl.join(", "));
            if nu == 0 {
                prelude.push_str("    (void)u;\n");
            }
            for k in &used_signals {
                let k = usize::from(*k);
                let _ = writeln!(
                    prelude,
                    "    {pf}_signal_{v}(t, u, &{v}, &{d});",
                    v = vars[k][0],
                    d = vars[k][1]
                );
                for d in 0..2u8 {
                    if !used.contains(&(k as u8, d)) {
                        let _ = writeln!(prelude, "    (void){};", vars[k][usize::from(d)]);
                    }
                }
            }
        }
        for k in live {
            let g = &groups[k];
            let _ = writeln!(
                prelude,
                "    const double c{k} = {}; /* {} */",
                poly_c(&g.group.poly, &vars),
                comment(&g.label)
            );
        }
        prelude
    };
    let mut rhs_body = String::new();
    for (k, g) in groups.iter().enumerate() {
        let mut inner = String::new();
        if let Some(ai) = g.a {
            let _ = write!(
                inner,
                "        for (j = {lo}; j < {hi}; ++j) {{\n            s += m->a[{ai}][i][j] * x[j];\n        }}\n",
                lo = g.cols.0,
                hi = g.cols.1
            );
        }
        if let Some(bi) = g.b {
            let _ = writeln!(inner, "        s += m->b[{bi}][i];");
        }
        let _ = write!(
            rhs_body,
            "        s = 0.0;\n{inner}        acc += c{k} * s;\n"
        );
    }
    let _ = write!(
        src,
        "
void {pf}_rhs(const {pf}_model *m, double t, const double *x, const double *u, double *dx)
{{
    size_t i, j;
    double s, acc;
{prelude}    (void)j;
    for (i = 0; i < {n}; ++i) {{
        dx[i] = x[{n} + i];
    }}
    for (i = 0; i < {n}; ++i) {{
        acc = 0.0;
{rhs_body}        dx[{n} + i] = acc;
    }}
}}
",
        prelude = prelude(false)
    );
    let mut jac_body = String::new();
    for (k, g) in groups.iter().enumerate() {
        if let Some(ai) = g.a {
            let _ = write!(
                jac_body,
                "        for (j = {lo}; j < {hi}; ++j) {{\n            jac[({n} + i) * {ns} + j] += c{k} * m->a[{ai}][i][j];\n        }}\n",
                lo = g.cols.0,
                hi = g.cols.1
            );
        }
    }
    let _ = write!(
        src,
        "
void {pf}_jacobian(const {pf}_model *m, double t, const double *u, double *jac)
{{
    size_t i, j;
{prelude}    (void)m;
    (void)j;
    memset(jac, 0, sizeof(double) * {ns} * {ns});
    for (i = 0; i < {n}; ++i) {{
        jac[i * {ns} + {n} + i] = 1.0;
{jac_body}    }}
}}
",
        prelude = prelude(true)
    );
    let mut out_body = String::new();
    for o in 0..no {
        let _ = writeln!(out_body, "    /* {} */", comment(&output_names[o]));
        if constant_outputs.contains(&o) {
            let _ = writeln!(out_body, "    s = m->out_c[{o}];");
        } else {
            let _ = writeln!(out_body, "    s = 0.0;");
        }
        if linear_outputs.contains(&o) {
            let _ = writeln!(
                out_body,
                "    for (i = 0; i < {ns}; ++i) {{\n        s += m->out_l[{o}][i] * x[i];\n    }}"
            );
        }
        if quadratic_outputs.contains(&o) {
            let _ = writeln!(
                out_body,
                "    for (i = 0; i < {n}; ++i) {{\n        for (j = 0; j < {n}; ++j) {{\n            s += x[i] * m->out_q[{o}][i][j] * x[j];\n        }}\n    }}"
            );
        }
        let _ = writeln!(out_body, "    y[{o}] = s;");
    }
    let _ = write!(
        src,
        "
void {pf}_outputs(const {pf}_model *m, double t, const double *x, const double *u, double *y)
{{
    size_t i, j;
    double s;
    (void)m;
    (void)t;
    (void)u;
    (void)x;
    (void)i;
    (void)j;
    (void)s;
    (void)y;
{out_body}}}
"
    );
    Ok(CSource {
        header,
        source: src,
    })
}

fn profile_label(p: &Profile) -> String {
    match p {
        Profile::Zero => "zero".into(),
        Profile::Constant { value } => format!("constant {value:?}"),
        Profile::Ramp { rate, initial } => format!("ramp {initial:?} + {rate:?} t"),
        Profile::SpinUp {
            final_value,
            ramp_time,
        } => format!("spin-up to {final_value:?} over {ramp_time:?}"),
        Profile::OneMinusCos {
            amplitude,
            frequency,
        } => format!("{amplitude:?} (1 - cos({frequency:?} t))"),
        Profile::Sine {
            amplitude,
            frequency,
            phase,
        } => format!("{amplitude:?} sin({frequency:?} t + {phase:?})"),
        Profile::Table(t) => format!("table of {} points, cubic spline", t.times().len()),
    }
}

fn factor_name(signals: &[String], s: &SignalRef) -> String {
    crate::specialize::signal_name(signals, s)
}

fn render_poly(poly: &[(Vec<(SignalRef, u32)>, f64)], signals: &[String]) -> String {
    let mut out = String::new();
    for (k, (f, c)) in poly.iter().enumerate() {
        let m = if f.is_empty() {
            "1".to_string()
        } else {
            f.iter()
                .map(|(s, p)| {
                    let v = factor_name(signals, s);
                    if *p == 1 { v } else { format!("{v}^{p}") }
                })
                .collect::<Vec<_>>()
                .join(" ")
        };
        if k > 0 {
            out.push_str(if *c < 0.0 { " - " } else { " + " });
        } else if *c < 0.0 {
            out.push('-');
        }
        if c.abs() == 1.0 {
            out.push_str(&m);
        } else {
            let _ = write!(out, "{:?} {m}", c.abs());
        }
    }
    out
}

/// The C expression of a group's factor.
fn poly_c(poly: &[(Vec<(SignalRef, u32)>, f64)], vars: &[[String; 2]]) -> String {
    let terms: Vec<String> = poly
        .iter()
        .map(|(f, c)| {
            let mut e = lit(*c);
            for (s, p) in f {
                let v = &vars[usize::from(s.signal)][usize::from(s.derivative)];
                for _ in 0..*p {
                    e.push_str(" * ");
                    e.push_str(v);
                }
            }
            e
        })
        .collect();
    if terms.is_empty() {
        "0.0".into()
    } else {
        terms.join(" + ")
    }
}
