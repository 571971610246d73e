//! The `check` phase: names, types and smoothness of a parsed model, with
//! every problem reported together.
//!
//! What is checked:
//!
//! - every name is defined, and defined once (with "did you mean"
//!   suggestions); let-bindings, the displacement and the position may refer
//!   to each other in any order, but not in a cycle;
//! - types: each expression is a scalar or a vector; `cross`, `dot`, `dt_A`,
//!   `dt_N` take vectors; the displacement, position, velocity and
//!   hand-stated items are vectors; the density and strain energy scalars;
//!   `+`/`-` need equal types, `*` at most one vector, `/` and `^` scalars;
//! - built-ins are called with the right number and kind of arguments;
//! - fields have a known mode family and a non-zero mode count, and no
//!   expression (directly or through let-bindings) needs a higher
//!   x-derivative of a field than its family supports;
//! - the domain starts at 0 and ends at an expression of constants;
//!   `int` and `at` limits are expressions of constants and the spatial
//!   variable; the density is one of constants and the variable; point
//!   masses are expressions of constants;
//! - `phi(f, i)` appears only in hand-stated (`check`/`use`) items, and
//!   only of expanded fields, and hand-stated partial velocities name
//!   expanded fields;
//! - the required items are present: `density`, `strain_energy`,
//!   `displacement`, `position` (`velocity` is optional: `auto`);
//! - the optional `dissipation` (a Rayleigh dissipation function per unit
//!   length) is a scalar that depends on a rate: a `dt_A(...)` (or
//!   `dt_N(...)`) of an expression of the fields, written in the item itself
//!   or in a let-binding it uses. Inside the dissipation `dt_A` also takes
//!   scalars (`dt_A(u2)`: the rate of a field). A dissipation without any
//!   rate (`1/2 * EA * d(s, x)^2`) is refused: it is a strain energy. That
//!   it is exactly a quadratic form in the rates (Rayleigh's
//!   `R = 1/2 qdot^T C qdot`, with `C` made of constants, the spatial
//!   variable and mode functions, no coordinate and no motion signal) is
//!   checked by `derive`, which sees the expanded form.
//!
//! - free speeds, rigid bodies and loads (`docs/free-speeds.md`): a free
//!   speed is a component of the frame's velocities, declared free once,
//!   with `angle` (angular) or `position` (base velocity); rigid bodies are
//!   in the model's frame, with inertias and masses of constants and a
//!   centre of constants and basis vectors; axes are basis vectors; a
//!   torque acts on a declared rigid body (not the elastic one); a force's
//!   point is an expression of constants; input names are new (not a
//!   constant, signal or free speed) and, like free coordinates, never used
//!   in expressions.
//!
//! Time derivatives of the frame's signals are implied, named `d` + the
//! signal (`dw1`, `dv2`); they may be used in hand-stated items only.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::Path;

use proc_macro2::Span;

use crate::ast::{BinOp, Expr, HandMode, HandTarget, ModeCount, Model, Name, Velocity};
use crate::diagnostic::{Diagnostic, Diagnostics, SourceSpan, suggest};
use crate::parse::full_span;

/// The type of an expression.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Ty {
    /// A scalar (a number, a constant, a signal, a field, ...).
    Scalar,
    /// A vector (of the moving frame's basis).
    Vector,
}

impl fmt::Display for Ty {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Ty::Scalar => "scalar",
            Ty::Vector => "vector",
        })
    }
}

/// What the `check` phase learned about a valid model.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CheckReport {
    /// Each let-binding's type, in declaration order.
    pub lets: Vec<(String, Ty)>,
    /// Each item's type, keyed `density`, `displacement`, `position`,
    /// `velocity` (when given), `strain_energy`, `point_mass`,
    /// `check partial_velocity(u2)`, `use acceleration`, ... in source order
    /// of kinds as listed.
    pub items: Vec<(String, Ty)>,
    /// The highest x-derivative of each field that any expression needs
    /// (directly or through let-bindings); 0 for fields used underived.
    pub derivative_orders: BTreeMap<String, u32>,
}

impl CheckReport {
    /// The type of a let-binding.
    #[must_use]
    pub fn let_type(&self, name: &str) -> Option<Ty> {
        self.lets.iter().find(|(n, _)| n == name).map(|(_, t)| *t)
    }

    /// The type of an item by its key (see [`CheckReport::items`]).
    #[must_use]
    pub fn item_type(&self, key: &str) -> Option<Ty> {
        self.items.iter().find(|(n, _)| n == key).map(|(_, t)| *t)
    }
}

/// Built-in function names (besides `dt_` + the frame's name).
const BUILTINS: &[&str] = &["int", "d", "dt_N", "cross", "dot", "phi", "at"];

/// Family names probed for "did you mean" suggestions of unknown families.
const FAMILY_PROBES: &[&str] = &[
    "axial",
    "bending",
    "polynomial",
    "torsion",
    "chebyshev",
    "legendre",
    "sine",
    "cosine",
];

/// Deepest chain of let-bindings followed when tracing derivative orders.
const MAX_LET_CHAIN: usize = 64;

/// Checks a parsed model. `families` maps a mode-family name to the highest
/// x-derivative its mode functions support (`None`: unknown family).
///
/// The returned [`Diagnostics`] carry no file name or source (this phase
/// does not see them): attach them with [`Diagnostics::with_source`], or use
/// [`check_str`].
///
/// # Errors
///
/// All the problems found, sorted by position.
pub fn check(
    model: &Model,
    families: &dyn Fn(&str) -> Option<u8>,
) -> Result<CheckReport, Diagnostics> {
    let mut c = Checker::new(model, families);
    c.run();
    if c.diags.is_empty() {
        Ok(c.report)
    } else {
        let mut d = Diagnostics::default();
        c.diags.sort_by_key(|d| d.span);
        for diag in c.diags {
            d.push(diag);
        }
        Err(d)
    }
}

/// Whether the description is accurate enough for equations of `order`:
/// its `accurate_to order K` item (1 without one) must be at least `order`.
///
/// What is decidable: only the declaration. Whether the kinematics and the
/// strain energy *are* the right series to degree `order + 1` is not, in
/// general: the description is the model, and a polynomial written in it
/// cannot be told apart from a truncated series (an inextensibility test,
/// say, would refuse classical linear kinematics, whose axial coordinate is
/// a displacement, not a stretch, and which is exact for what it assumes).
/// So the modeller states the order, and a higher order asked of the
/// description is an error here rather than silently wrong equations.
///
/// # Errors
/// A diagnostic at the `accurate_to` item (or at the model name when there
/// is none) saying what is declared and what was asked.
pub fn check_order(model: &Model, order: u8) -> Result<(), Diagnostic> {
    let declared = model.accurate_order();
    if order <= declared {
        return Ok(());
    }
    let asked = format!(
        "order {order} asked of model `{}`, whose description is accurate to order {declared} only",
        model.name.text
    );
    let help = format!(
        "equations of order {order} need the kinematics and the strain energy exact to degree {} \
         in the deformation; make them so and declare it with `accurate_to order {order};`, \
         or ask for order {declared}",
        u32::from(order) + 1
    );
    Err(match &model.accuracy {
        Some(a) => Diagnostic::new(asked, a.span)
            .with_label(format!("declared accurate to order {declared} here"))
            .with_help(help),
        None => Diagnostic::new(asked, model.name.span)
            .with_label("no `accurate_to` item: accurate to order 1 (linearized)")
            .with_help(help),
    })
}

/// Parses and checks description text; diagnostics of both phases come
/// with `file` and `source` attached.
///
/// # Errors
///
/// The parse errors, or else all the check errors.
pub fn check_str(
    source: &str,
    file: &str,
    families: &dyn Fn(&str) -> Option<u8>,
) -> Result<(Model, CheckReport), Diagnostics> {
    let model = crate::parse::parse_str(source, file)?;
    let report = check(&model, families).map_err(|d| d.with_source(file, source))?;
    Ok((model, report))
}

/// Reads, parses and checks a description file.
///
/// # Errors
///
/// An unreadable file, or the errors of [`check_str`].
pub fn check_file(
    path: &Path,
    families: &dyn Fn(&str) -> Option<u8>,
) -> Result<(Model, CheckReport), Diagnostics> {
    let (model, source) = crate::parse::parse_file(path)?;
    let file = path.display().to_string();
    let report = check(&model, families).map_err(|d| d.with_source(file, source))?;
    Ok((model, report))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum DefKind {
    Let,
    Displacement,
    Position,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Constant,
    Signal,
    SignalRate,
    Basis,
    AngularVelocity,
    BaseVelocity,
    Variable,
    Field(usize),
    Def(usize),
    ModeCount,
    /// A load's input signal (`torque T ...`).
    Input,
    /// A rigid body.
    RigidBody,
    /// A free speed's generalized coordinate (`theta3`).
    FreeCoordinate,
}

impl Kind {
    fn describe(self, defs: &[Def<'_>]) -> &'static str {
        match self {
            Kind::Constant => "a constant",
            Kind::Signal => "a signal",
            Kind::SignalRate => "a signal's time derivative",
            Kind::Basis => "a basis vector",
            Kind::AngularVelocity => "the frame's angular velocity",
            Kind::BaseVelocity => "the base point's velocity",
            Kind::Variable => "the spatial variable",
            Kind::Field(_) => "a field",
            Kind::Def(i) => match defs.get(i).map(|d| d.kind) {
                Some(DefKind::Displacement) => "the displacement",
                Some(DefKind::Position) => "the position",
                _ => "a let-binding",
            },
            Kind::ModeCount => "a mode count",
            Kind::Input => "a load's input",
            Kind::RigidBody => "a rigid body",
            Kind::FreeCoordinate => "a free speed's coordinate",
        }
    }
}

#[derive(Clone, Copy)]
struct Sym {
    kind: Kind,
    span: Span,
}

struct Def<'a> {
    name: &'a Name,
    value: &'a Expr,
    kind: DefKind,
}

#[derive(Clone, Copy, Default)]
struct Ctx {
    /// Inside a hand-stated item: `phi` and signal rates allowed.
    hand: bool,
    /// An unknown name here is most likely a field never expanded.
    field_expected: bool,
    /// Inside the dissipation: `dt_A` also takes scalars (rates of fields).
    rates: bool,
}

/// (field index, derivative order, through which let-binding).
type Demand = (usize, u32, Option<String>);

struct Checker<'a> {
    model: &'a Model,
    families: &'a dyn Fn(&str) -> Option<u8>,
    syms: HashMap<String, Sym>,
    defs: Vec<Def<'a>>,
    def_ty: Vec<Option<Ty>>,
    dt_frame: String,
    diags: Vec<Diagnostic>,
    report: CheckReport,
    memo: HashMap<(usize, u32), Vec<Demand>>,
    /// Reported derivative problems, to avoid repeats: (site, field).
    reported_orders: Vec<(Option<SourceSpan>, usize)>,
}

fn ordinal(n: u32) -> String {
    let suffix = match (n % 10, n % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{n}{suffix}")
}

fn describe(e: &Expr) -> Option<String> {
    full_span(e)
        .source_text()
        .filter(|t| t.chars().count() <= 30 && !t.contains('\n'))
        .map(|t| format!("`{t}`"))
}

fn a_or_an(t: Ty) -> &'static str {
    match t {
        Ty::Scalar => "a scalar",
        Ty::Vector => "a vector",
    }
}

fn join(a: Span, b: Span) -> Span {
    a.join(b).unwrap_or(a)
}

impl<'a> Checker<'a> {
    fn new(model: &'a Model, families: &'a dyn Fn(&str) -> Option<u8>) -> Self {
        Checker {
            model,
            families,
            syms: HashMap::new(),
            defs: Vec::new(),
            def_ty: Vec::new(),
            dt_frame: format!("dt_{}", model.frame.name.text),
            diags: Vec::new(),
            report: CheckReport::default(),
            memo: HashMap::new(),
            reported_orders: Vec::new(),
        }
    }

    fn error(&mut self, d: Diagnostic) {
        self.diags.push(d);
    }

    fn is_builtin(&self, name: &str) -> bool {
        BUILTINS.contains(&name) || name == self.dt_frame
    }

    fn define(&mut self, name: &Name, kind: Kind) {
        if self.is_builtin(&name.text) {
            self.error(
                Diagnostic::new(
                    format!("`{}` is the name of a built-in function", name.text),
                    name.span,
                )
                .with_label("choose another name"),
            );
            return;
        }
        if let Some(prev) = self.syms.get(&name.text).copied() {
            if prev.kind == Kind::ModeCount && kind == Kind::ModeCount {
                return; // fields may share a mode-count parameter
            }
            let what = prev.kind.describe(&self.defs);
            let start = prev.span.start();
            self.error(
                Diagnostic::new(format!("`{}` is defined twice", name.text), name.span)
                    .with_label(format!("`{}` is already defined as {what}", name.text))
                    .with_help(format!(
                        "first defined at line {}, column {}",
                        start.line,
                        start.column + 1
                    )),
            );
            return;
        }
        self.syms.insert(
            name.text.clone(),
            Sym {
                kind,
                span: name.span,
            },
        );
    }

    fn run(&mut self) {
        let model = self.model;
        let frame = &model.frame;
        let body = &model.body;

        // --- names
        for b in &frame.basis {
            self.define(b, Kind::Basis);
        }
        self.define(&frame.angular_velocity, Kind::AngularVelocity);
        for s in &frame.w_components {
            self.define(s, Kind::Signal);
        }
        self.define(&frame.base_velocity, Kind::BaseVelocity);
        for s in &frame.v_components {
            self.define(s, Kind::Signal);
        }
        for c in &model.constants {
            self.define(c, Kind::Constant);
        }
        self.define(&body.var, Kind::Variable);
        for (i, f) in body.fields.iter().enumerate() {
            self.define(&f.name, Kind::Field(i));
        }
        for f in &body.fields {
            if let ModeCount::Param(p) = &f.count {
                self.define(p, Kind::ModeCount);
            }
        }
        for l in &body.lets {
            self.defs.push(Def {
                name: &l.name,
                value: &l.value,
                kind: DefKind::Let,
            });
        }
        if let Some(d) = &body.displacement {
            self.defs.push(Def {
                name: &d.name,
                value: &d.value,
                kind: DefKind::Displacement,
            });
        }
        if let Some(p) = &body.position {
            self.defs.push(Def {
                name: &p.name,
                value: &p.value,
                kind: DefKind::Position,
            });
        }
        for i in 0..self.defs.len() {
            let name = self.defs[i].name;
            self.define(name, Kind::Def(i));
        }
        self.define_free_items();
        for s in frame.w_components.iter().chain(&frame.v_components) {
            let rate = format!("d{}", s.text);
            self.syms.entry(rate).or_insert(Sym {
                kind: Kind::SignalRate,
                span: s.span,
            });
        }

        // --- fields
        for f in &body.fields {
            if (self.families)(&f.family.text).is_none() {
                let known: Vec<&str> = FAMILY_PROBES
                    .iter()
                    .copied()
                    .filter(|p| (self.families)(p).is_some())
                    .collect();
                let mut label = if known.is_empty() {
                    "expected a known mode family".to_string()
                } else {
                    let list: Vec<String> = known.iter().map(|k| format!("`{k}`")).collect();
                    format!("expected one of {}", list.join(", "))
                };
                if let Some(s) = suggest(&f.family.text, known.iter().copied()) {
                    label = format!("{label} (did you mean `{s}`?)");
                }
                self.error(
                    Diagnostic::new(
                        format!("unknown mode family `{}`", f.family.text),
                        f.family.span,
                    )
                    .with_label(label),
                );
            }
            if let ModeCount::Fixed(0, span) = f.count {
                self.error(
                    Diagnostic::new(format!("field `{}` has no modes", f.name.text), span)
                        .with_label("the mode count must be at least 1"),
                );
            }
        }

        // --- domain
        match &body.lower {
            Expr::Number { num: 0, .. } => {}
            other => {
                let found = describe(other).unwrap_or_else(|| "another expression".into());
                self.error(
                    Diagnostic::new("the domain must start at 0", full_span(other))
                        .with_label(format!("found {found}"))
                        .with_help(format!(
                            "write `{} in 0..L`; put an offset in the position instead, \
                             e.g. `position r = (R + x) * a1;`",
                            body.var.text
                        )),
                );
            }
        }
        let _ = self.limit(&body.upper, false, "the domain's upper end");

        // --- definitions, in dependency order
        self.check_defs();

        // --- items
        let ctx = Ctx::default();
        if let Some(e) = &body.density
            && self.limit(e, true, "the density")
            && let Some(t) = self.expect(e, Ty::Scalar, "the density", ctx)
        {
            self.report.items.push(("density".into(), t));
        }
        if body.displacement.is_some() {
            self.report.items.push(("displacement".into(), Ty::Vector));
        }
        if body.position.is_some() {
            self.report.items.push(("position".into(), Ty::Vector));
        }
        if let Some(Velocity::Given(e)) = &body.velocity
            && let Some(t) = self.expect(e, Ty::Vector, "the velocity", ctx)
        {
            self.report.items.push(("velocity".into(), t));
        }
        if let Some(e) = &body.strain_energy
            && let Some(t) = self.expect(e, Ty::Scalar, "the strain energy", ctx)
        {
            self.report.items.push(("strain_energy".into(), t));
        }
        if let Some(e) = &body.dissipation {
            let dctx = Ctx { rates: true, ..ctx };
            if let Some(t) = self.expect(e, Ty::Scalar, "the dissipation", dctx) {
                if self.has_rate(e, 0) {
                    self.report.items.push(("dissipation".into(), t));
                } else {
                    // An example on a field of the body, bending if any.
                    let (first, order) = body
                        .fields
                        .iter()
                        .find(|f| f.family.text == "bending")
                        .map(|f| (f.name.text.as_str(), 2))
                        .or_else(|| body.fields.first().map(|f| (f.name.text.as_str(), 1)))
                        .unwrap_or(("u2", 2));
                    self.error(
                        Diagnostic::new("the dissipation does not depend on any rate", full_span(e))
                            .with_label(
                                "no `dt_A(...)` of a field here: this is a strain energy, \
                                 not a dissipation",
                            )
                            .with_help(format!(
                                "a Rayleigh dissipation function is quadratic in the rates, \
                                 e.g. `dissipation = 1/2 * eta * EI * d(dt_A({first}), {}, {order})^2;`; \
                                 put energies of the deformation in `strain_energy`",
                                body.var.text
                            )),
                    );
                }
            }
        }
        for pm in &body.point_masses {
            let _ = self.limit(&pm.mass, false, "a point mass");
            let _ = self.limit(&pm.at, false, "a point mass's position");
            self.report.items.push(("point_mass".into(), Ty::Scalar));
        }
        for h in &body.hand_stated {
            let word = match h.mode {
                HandMode::Check => "check",
                HandMode::Use => "use",
            };
            let key = match &h.target {
                HandTarget::PartialVelocity(f) => {
                    self.partial_velocity_target(f);
                    format!("{word} partial_velocity({})", f.text)
                }
                HandTarget::Acceleration(_) => format!("{word} acceleration"),
            };
            let what = match &h.target {
                HandTarget::PartialVelocity(_) => "a hand-stated partial velocity",
                HandTarget::Acceleration(_) => "a hand-stated acceleration",
            };
            let hctx = Ctx {
                hand: true,
                field_expected: false,
                rates: false,
            };
            if let Some(t) = self.expect(&h.value, Ty::Vector, what, hctx) {
                self.report.items.push((key, t));
            }
        }

        self.check_free_items();

        // --- missing items
        let missing: [(bool, &str, &str); 4] = [
            (body.density.is_none(), "density", "density rho;"),
            (
                body.displacement.is_none(),
                "displacement",
                "displacement u = u1 * a1 + u2 * a2 + u3 * a3;",
            ),
            (body.position.is_none(), "position", "position r = x * a1;"),
            (
                body.strain_energy.is_none(),
                "strain_energy",
                "strain_energy = 1/2 * EA * d(u1, x)^2 + ...;",
            ),
        ];
        for (is_missing, item, example) in missing {
            if is_missing {
                self.error(
                    Diagnostic::new(
                        format!("body `{}` has no `{item}`", body.name.text),
                        body.name.span,
                    )
                    .with_label(format!("missing `{item}` item"))
                    .with_help(format!("add e.g. `{example}`")),
                );
            }
        }

        // --- smoothness
        self.check_orders();

        for (i, d) in self.defs.iter().enumerate() {
            if d.kind == DefKind::Let
                && let Some(Some(t)) = self.def_ty.get(i)
            {
                self.report.lets.push((d.name.text.clone(), *t));
            }
        }
    }

    /// Names of the free speeds, rigid bodies and loads.
    fn define_free_items(&mut self) {
        let model = self.model;
        for f in &model.frame.free {
            self.define(&f.coordinate, Kind::FreeCoordinate);
        }
        for rb in &model.rigid_bodies {
            if rb.name.text == model.body.name.text {
                self.error(
                    Diagnostic::new(
                        format!("rigid body `{}` has the elastic body's name", rb.name.text),
                        rb.name.span,
                    )
                    .with_label("choose another name")
                    .with_help(format!(
                        "the elastic body `{}` is declared on line {}",
                        model.body.name.text,
                        model.body.name.span.start().line
                    )),
                );
                continue;
            }
            self.define(&rb.name, Kind::RigidBody);
        }
        let inputs = model
            .torques
            .iter()
            .map(|t| &t.input)
            .chain(model.body.forces.iter().map(|f| &f.input));
        for input in inputs {
            if let Some(free) = model.frame.free.iter().find(|f| f.speed.text == input.text) {
                self.error(
                    Diagnostic::new(
                        format!(
                            "`{}` is a free speed and cannot also be an input",
                            input.text
                        ),
                        input.span,
                    )
                    .with_label("a free speed is a state of the system, not a signal of time")
                    .with_help(format!(
                        "declared free on line {}; name the load's input otherwise, e.g. `T`",
                        free.span.start().line
                    )),
                );
                continue;
            }
            self.define(input, Kind::Input);
        }
    }

    /// That `axis` is a basis vector of the frame.
    fn axis(&mut self, axis: &Name) {
        let basis = &self.model.frame.basis;
        if basis.iter().any(|b| b.text == axis.text) {
            return;
        }
        let list: Vec<String> = basis.iter().map(|b| format!("`{}`", b.text)).collect();
        let mut label = format!(
            "expected a basis vector of frame `{}`: {}",
            self.model.frame.name.text,
            list.join(", ")
        );
        if let Some(s) = suggest(&axis.text, basis.iter().map(|b| b.text.as_str())) {
            label = format!("{label} (did you mean `{s}`?)");
        }
        self.error(
            Diagnostic::new(format!("unknown axis `{}`", axis.text), axis.span).with_label(label),
        );
    }

    /// A vector of constants and basis vectors (a rigid body's centre).
    fn constant_vector(&mut self, e: &Expr, what: &str) {
        if self.expect(e, Ty::Vector, what, Ctx::default()).is_none() {
            return;
        }
        // `expect` has reported unknown names already.
        self.only_names(
            e,
            what,
            "constants and basis vectors",
            |k| matches!(k, Kind::Constant | Kind::Basis),
            false,
        );
    }

    /// Free speeds, rigid bodies and loads.
    fn check_free_items(&mut self) {
        let model = self.model;
        let frame = &model.frame;
        let mut seen: Vec<&crate::ast::FreeDecl> = Vec::new();
        for f in &frame.free {
            let angular = frame.w_components.iter().any(|c| c.text == f.speed.text);
            let base = frame.v_components.iter().any(|c| c.text == f.speed.text);
            if !angular && !base {
                let comps: Vec<&str> = frame
                    .w_components
                    .iter()
                    .chain(&frame.v_components)
                    .map(|c| c.text.as_str())
                    .collect();
                let list: Vec<String> = comps.iter().map(|c| format!("`{c}`")).collect();
                let mut label = format!(
                    "expected a component of the frame's angular or base velocity: {}",
                    list.join(", ")
                );
                if let Some(s) = suggest(&f.speed.text, comps.iter().copied()) {
                    label = format!("{label} (did you mean `{s}`?)");
                }
                self.error(
                    Diagnostic::new(
                        format!("unknown velocity component `{}`", f.speed.text),
                        f.speed.span,
                    )
                    .with_label(label),
                );
                continue;
            }
            let want = if angular { "angle" } else { "position" };
            if f.keyword.text != want {
                let what = if angular {
                    "an angular-velocity component: its coordinate is an angle"
                } else {
                    "a base-velocity component: its coordinate is a position"
                };
                self.error(
                    Diagnostic::new(format!("`{}` is {what}", f.speed.text), f.keyword.span)
                        .with_label(format!("expected `{want}`"))
                        .with_help(format!(
                            "write `free {} {want} {};`",
                            f.speed.text, f.coordinate.text
                        )),
                );
            }
            if let Some(first) = seen.iter().find(|p| p.speed.text == f.speed.text) {
                self.error(
                    Diagnostic::new(
                        format!("`{}` is declared free twice", f.speed.text),
                        f.speed.span,
                    )
                    .with_label("already declared free")
                    .with_help(format!(
                        "first declared free on line {}",
                        first.span.start().line
                    )),
                );
                continue;
            }
            seen.push(f);
        }
        for rb in &model.rigid_bodies {
            if rb.frame.text != frame.name.text {
                let mut label = format!("the model's frame is `{}`", frame.name.text);
                if suggest(&rb.frame.text, [frame.name.text.as_str()]).is_some() {
                    label = format!("{label} (did you mean `{}`?)", frame.name.text);
                }
                self.error(
                    Diagnostic::new(format!("unknown frame `{}`", rb.frame.text), rb.frame.span)
                        .with_label(label),
                );
            }
            for item in &rb.inertia {
                match item {
                    crate::ast::Inertia::About { moment, axis, .. } => {
                        let _ = self.limit(moment, false, "a moment of inertia");
                        self.axis(axis);
                    }
                    crate::ast::Inertia::Dyadic { components, .. } => {
                        for c in components {
                            let _ = self.limit(c, false, "an inertia component");
                        }
                    }
                }
            }
            if let Some(m) = &rb.mass {
                let _ = self.limit(&m.mass, false, "a rigid body's mass");
                if let Some(at) = &m.at {
                    self.constant_vector(at, "a rigid body's centre of mass");
                }
            }
        }
        for t in &model.torques {
            self.axis(&t.axis);
            let rigid: Vec<&str> = model
                .rigid_bodies
                .iter()
                .map(|b| b.name.text.as_str())
                .collect();
            if rigid.contains(&t.body.text.as_str()) {
                continue;
            }
            let (message, label) = if t.body.text == model.body.name.text {
                (
                    format!("a torque on the elastic body `{}`", t.body.text),
                    "torques act on rigid bodies; load the beam with `force`".to_string(),
                )
            } else {
                let mut label = if rigid.is_empty() {
                    "the model has no rigid body; declare one with `rigid NAME in A { ... }`"
                        .to_string()
                } else {
                    let list: Vec<String> = rigid.iter().map(|r| format!("`{r}`")).collect();
                    format!("expected a rigid body: {}", list.join(", "))
                };
                if let Some(s) = suggest(&t.body.text, rigid.iter().copied()) {
                    label = format!("{label} (did you mean `{s}`?)");
                }
                (format!("unknown rigid body `{}`", t.body.text), label)
            };
            self.error(Diagnostic::new(message, t.body.span).with_label(label));
        }
        for f in &model.body.forces {
            let _ = self.limit(&f.at, false, "a force's point");
            self.axis(&f.axis);
        }
    }

    fn partial_velocity_target(&mut self, f: &Name) {
        let fields: Vec<&str> = self
            .model
            .body
            .fields
            .iter()
            .map(|f| f.name.text.as_str())
            .collect();
        let list = fields
            .iter()
            .map(|f| format!("`{f}`"))
            .collect::<Vec<_>>()
            .join(", ");
        match self.syms.get(&f.text).copied() {
            Some(Sym {
                kind: Kind::Field(_),
                ..
            }) => {}
            Some(sym) => {
                let what = sym.kind.describe(&self.defs);
                self.error(
                    Diagnostic::new(
                        format!(
                            "partial velocity of `{}`, which is not an expanded field",
                            f.text
                        ),
                        f.span,
                    )
                    .with_label(format!("`{}` is {what}", f.text))
                    .with_help(format!(
                        "partial velocities are stated for expanded fields: {list}"
                    )),
                );
            }
            None => {
                let mut label = "expected an expanded field".to_string();
                if let Some(s) = suggest(&f.text, fields.iter().copied()) {
                    label = format!("{label} (did you mean `{s}`?)");
                }
                self.error(
                    Diagnostic::new(format!("unknown field `{}`", f.text), f.span)
                        .with_label(label),
                );
            }
        }
    }

    // ------------------------------------------------------------------
    // Definitions

    fn check_defs(&mut self) {
        let n = self.defs.len();
        let deps: Vec<Vec<usize>> = (0..n).map(|i| self.def_deps(self.defs[i].value)).collect();
        let mut state = vec![0u8; n];
        let mut in_cycle = vec![false; n];
        let mut order = Vec::with_capacity(n);
        for s in 0..n {
            if state[s] != 0 {
                continue;
            }
            state[s] = 1;
            let mut stack: Vec<(usize, usize)> = vec![(s, 0)];
            while let Some(top) = stack.last_mut() {
                let (v, k) = *top;
                if k < deps[v].len() {
                    top.1 += 1;
                    let w = deps[v][k];
                    if state[w] == 0 {
                        state[w] = 1;
                        stack.push((w, 0));
                    } else if state[w] == 1 {
                        let pos = stack.iter().position(|(u, _)| *u == w).unwrap_or(0);
                        let cycle: Vec<usize> = stack[pos..].iter().map(|(u, _)| *u).collect();
                        if cycle.iter().all(|u| !in_cycle[*u]) {
                            let mut path: Vec<String> = cycle
                                .iter()
                                .map(|u| format!("`{}`", self.defs[*u].name.text))
                                .collect();
                            path.push(format!("`{}`", self.defs[w].name.text));
                            let name = self.defs[w].name;
                            self.error(
                                Diagnostic::new(
                                    format!("`{}` is defined in terms of itself", name.text),
                                    name.span,
                                )
                                .with_label(format!("cycle: {}", path.join(" -> "))),
                            );
                        }
                        for u in cycle {
                            in_cycle[u] = true;
                        }
                    }
                } else {
                    state[v] = 2;
                    order.push(v);
                    stack.pop();
                }
            }
        }
        self.def_ty = vec![None; n];
        for v in order {
            let value = self.defs[v].value;
            let kind = self.defs[v].kind;
            let name = &self.defs[v].name.text;
            let ctx = Ctx {
                hand: false,
                field_expected: kind == DefKind::Displacement,
                rates: false,
            };
            let t = match kind {
                DefKind::Let => self.ty(value, ctx),
                DefKind::Displacement => {
                    let what = format!("the displacement `{name}`");
                    self.expect(value, Ty::Vector, &what, ctx)
                        .map(|_| Ty::Vector)
                }
                DefKind::Position => {
                    let what = format!("the position `{name}`");
                    self.expect(value, Ty::Vector, &what, ctx)
                        .map(|_| Ty::Vector)
                }
            };
            if !in_cycle[v] {
                self.def_ty[v] = t;
            }
        }
    }

    /// The definitions an expression refers to.
    fn def_deps(&self, e: &Expr) -> Vec<usize> {
        let mut out = Vec::new();
        let mut stack = vec![e];
        while let Some(e) = stack.pop() {
            match e {
                Expr::Number { .. } => {}
                Expr::Ident(n) => {
                    if let Some(Sym {
                        kind: Kind::Def(i), ..
                    }) = self.syms.get(&n.text)
                        && !out.contains(i)
                    {
                        out.push(*i);
                    }
                }
                Expr::Neg { expr, .. } => stack.push(expr),
                Expr::Binary { lhs, rhs, .. } => {
                    stack.push(lhs);
                    stack.push(rhs);
                }
                Expr::Call { args, .. } => stack.extend(args.iter()),
            }
        }
        out
    }

    // ------------------------------------------------------------------
    // Types

    /// Type-checks `e` and requires type `want`; `None` if it has an error.
    fn expect(&mut self, e: &Expr, want: Ty, what: &str, ctx: Ctx) -> Option<Ty> {
        let got = self.ty(e, ctx)?;
        if got != want {
            let label = match describe(e) {
                Some(t) => format!("{t} is {}", a_or_an(got)),
                None => format!("this is {}", a_or_an(got)),
            };
            let mut d = Diagnostic::new(
                format!("{what} must be {}, found {}", a_or_an(want), a_or_an(got)),
                full_span(e),
            )
            .with_label(label);
            if want == Ty::Vector {
                d = d.with_help("build vectors from the basis, e.g. `u2 * a2`");
            } else {
                d = d.with_help("take a component with `dot(v, a1)`");
            }
            self.error(d);
            return None;
        }
        Some(got)
    }

    fn unknown_ident(&mut self, n: &Name, ctx: Ctx) {
        if n.text == "i" {
            self.error(
                Diagnostic::new("unknown symbol `i`", n.span)
                    .with_label("the mode index `i` can only appear as `phi(f, i)`"),
            );
            return;
        }
        if self.is_builtin(&n.text) {
            self.error(
                Diagnostic::new(format!("`{}` is a built-in function", n.text), n.span)
                    .with_label("expected a value; call it with arguments"),
            );
            return;
        }
        let candidates: Vec<&str> = self
            .syms
            .iter()
            .filter(|(_, s)| {
                if ctx.field_expected {
                    matches!(s.kind, Kind::Field(_) | Kind::Def(_))
                } else {
                    !matches!(
                        s.kind,
                        Kind::ModeCount | Kind::Input | Kind::RigidBody | Kind::FreeCoordinate
                    ) && (ctx.hand || s.kind != Kind::SignalRate)
                }
            })
            .map(|(k, _)| k.as_str())
            .collect();
        let hint = suggest(&n.text, candidates).map(|s| format!(" (did you mean `{s}`?)"));
        if ctx.field_expected && hint.is_none() {
            self.error(
                Diagnostic::new(format!("field `{}` is used but never expanded", n.text), n.span)
                    .with_label(format!("no `field` or `let` defines `{}`", n.text))
                    .with_help(format!(
                        "declare it, e.g. `field {0} = bending(mu);`, or define it with `let {0} = ...;`",
                        n.text
                    )),
            );
            return;
        }
        self.error(
            Diagnostic::new(format!("unknown symbol `{}`", n.text), n.span).with_label(format!(
                "expected a constant, field, signal or let-binding{}",
                hint.unwrap_or_default()
            )),
        );
    }

    fn ty(&mut self, e: &Expr, ctx: Ctx) -> Option<Ty> {
        match e {
            Expr::Number { .. } => Some(Ty::Scalar),
            Expr::Ident(n) => {
                let Some(sym) = self.syms.get(&n.text).copied() else {
                    self.unknown_ident(n, ctx);
                    return None;
                };
                match sym.kind {
                    Kind::Constant | Kind::Signal | Kind::Variable | Kind::Field(_) => {
                        Some(Ty::Scalar)
                    }
                    Kind::SignalRate => {
                        if ctx.hand {
                            Some(Ty::Scalar)
                        } else {
                            self.error(
                                Diagnostic::new(format!("unknown symbol `{}`", n.text), n.span)
                                    .with_label(
                                        "signal rates can only be used in hand-stated items",
                                    ),
                            );
                            None
                        }
                    }
                    Kind::Basis | Kind::AngularVelocity | Kind::BaseVelocity => Some(Ty::Vector),
                    Kind::Def(i) => self.def_ty.get(i).copied().flatten(),
                    Kind::ModeCount => {
                        self.error(
                            Diagnostic::new(
                                format!("`{}` is a mode count, not a value", n.text),
                                n.span,
                            )
                            .with_label("mode counts cannot appear in expressions"),
                        );
                        None
                    }
                    k @ (Kind::Input | Kind::RigidBody | Kind::FreeCoordinate) => {
                        let what = k.describe(&self.defs);
                        self.error(
                            Diagnostic::new(format!("`{}` is {what}, not a value", n.text), n.span)
                                .with_label(format!("{what} cannot appear in expressions")),
                        );
                        None
                    }
                }
            }
            Expr::Neg { expr, .. } => self.ty(expr, ctx),
            Expr::Binary { op, lhs, rhs, span } => {
                let l = self.ty(lhs, ctx);
                let r = self.ty(rhs, ctx);
                let (l, r) = (l?, r?);
                let whole = join(full_span(lhs), full_span(rhs));
                let sides = || {
                    let ld = describe(lhs).unwrap_or_else(|| "the left side".into());
                    let rd = describe(rhs).unwrap_or_else(|| "the right side".into());
                    format!("{ld} is {}, {rd} is {}", a_or_an(l), a_or_an(r))
                };
                match op {
                    BinOp::Add | BinOp::Sub => {
                        if l == r {
                            return Some(l);
                        }
                        let msg = if *op == BinOp::Add {
                            format!("cannot add {} and {}", a_or_an(l), a_or_an(r))
                        } else {
                            format!("cannot subtract {} from {}", a_or_an(r), a_or_an(l))
                        };
                        self.error(Diagnostic::new(msg, whole).with_label(sides()));
                        None
                    }
                    BinOp::Mul => {
                        if l == Ty::Vector && r == Ty::Vector {
                            self.error(
                                Diagnostic::new("cannot multiply two vectors with `*`", *span)
                                    .with_label(sides())
                                    .with_help(
                                        "use `dot(a, b)` for the scalar product or \
                                         `cross(a, b)` for the vector product",
                                    ),
                            );
                            return None;
                        }
                        Some(if l == Ty::Vector || r == Ty::Vector {
                            Ty::Vector
                        } else {
                            Ty::Scalar
                        })
                    }
                    BinOp::Div => {
                        if r == Ty::Vector {
                            self.error(
                                Diagnostic::new("cannot divide by a vector", full_span(rhs))
                                    .with_label(sides()),
                            );
                            return None;
                        }
                        if let Some(found) = self.non_constant(rhs, 0) {
                            let divisor = describe(rhs).unwrap_or_else(|| "the divisor".into());
                            self.error(
                                Diagnostic::new(
                                    format!("cannot divide by {divisor}: it is not constant"),
                                    full_span(rhs),
                                )
                                .with_label(format!(
                                    "{found}; expected a product of constants and numbers"
                                ))
                                .with_help(
                                    "only constants can divide (`x / L`, `EA / (2 * L)`, \
                                     `1 / L^2`); the spatial variable, fields and signals cannot",
                                ),
                            );
                            return None;
                        }
                        Some(l)
                    }
                    BinOp::Pow => {
                        let exponent_ok =
                            matches!(**rhs, Expr::Number { num, den: 1, .. } if num >= 0);
                        if !exponent_ok {
                            self.error(
                                Diagnostic::new(
                                    "the exponent must be a non-negative integer literal",
                                    full_span(rhs),
                                )
                                .with_label("found another expression"),
                            );
                            return None;
                        }
                        if l == Ty::Vector {
                            let ld = describe(lhs).unwrap_or_else(|| "the base".into());
                            self.error(
                                Diagnostic::new("cannot raise a vector to a power", *span)
                                    .with_label(format!("{ld} is a vector"))
                                    .with_help("use `dot(v, v)` for the squared length"),
                            );
                            return None;
                        }
                        Some(Ty::Scalar)
                    }
                }
            }
            Expr::Call { func, args, span } => self.call(func, args, *span, ctx),
        }
    }

    /// Why a divisor is not a product of constants and numbers: the first
    /// non-constant part found (`\`x\` is the spatial variable`), or `None`
    /// when it is constant. Sums of constants pass here; `derive` refuses
    /// those that do not reduce to a single product.
    fn non_constant(&self, e: &Expr, depth: usize) -> Option<String> {
        let named = |what: &str| {
            let part = describe(e).unwrap_or_else(|| "a part".into());
            format!("{part} is {what}")
        };
        match e {
            Expr::Number { .. } => None,
            Expr::Ident(n) => match self.syms.get(&n.text).map(|s| s.kind)? {
                Kind::Def(i) => {
                    let value = self.defs.get(i)?.value;
                    // Cycles are reported elsewhere; stop following them.
                    if depth > self.defs.len() {
                        return None;
                    }
                    self.non_constant(value, depth + 1)
                        .map(|why| format!("`{}` is a let-binding and {why}", n.text))
                }
                k @ (Kind::Signal | Kind::SignalRate | Kind::Variable | Kind::Field(_)) => {
                    Some(named(k.describe(&self.defs)))
                }
                _ => None,
            },
            Expr::Neg { expr, .. } => self.non_constant(expr, depth),
            Expr::Binary {
                op: BinOp::Pow,
                lhs,
                ..
            } => self.non_constant(lhs, depth),
            Expr::Binary { lhs, rhs, .. } => self
                .non_constant(lhs, depth)
                .or_else(|| self.non_constant(rhs, depth)),
            Expr::Call { func, .. } => Some(named(&format!("a call of `{}`", func.text))),
        }
    }

    fn arity(&mut self, func: &Name, args: &[Expr], span: Span, ok: &[usize], form: &str) -> bool {
        if ok.contains(&args.len()) {
            return true;
        }
        let want = match ok {
            [n] => format!("{n} argument{}", if *n == 1 { "" } else { "s" }),
            _ => {
                let list: Vec<String> = ok.iter().map(ToString::to_string).collect();
                format!("{} arguments", list.join(" or "))
            }
        };
        self.error(
            Diagnostic::new(
                format!("`{}` takes {want}, found {}", func.text, args.len()),
                span,
            )
            .with_label(format!("expected `{form}`")),
        );
        // Still look for other problems in the arguments.
        for a in args {
            let _ = self.ty(a, Ctx::default());
        }
        false
    }

    fn call(&mut self, func: &Name, args: &[Expr], span: Span, ctx: Ctx) -> Option<Ty> {
        let name = func.text.as_str();
        let var = self.model.body.var.text.clone();
        match name {
            "int" => {
                if !self.arity(func, args, span, &[3], &format!("int(0, {var}, f)")) {
                    return None;
                }
                let _ = self.limit(&args[0], true, "an integration limit");
                let _ = self.limit(&args[1], true, "an integration limit");
                self.ty(&args[2], ctx)
            }
            "d" => {
                if !self.arity(
                    func,
                    args,
                    span,
                    &[2, 3],
                    &format!("d(f, {var})` or `d(f, {var}, n)"),
                ) {
                    return None;
                }
                let mut ok = true;
                match &args[1] {
                    Expr::Ident(n) if n.text == var => {}
                    other => {
                        let found = describe(other).unwrap_or_else(|| "an expression".into());
                        self.error(
                            Diagnostic::new(
                                format!("`d` differentiates in the spatial variable `{var}` only"),
                                full_span(other),
                            )
                            .with_label(format!("expected `{var}`, found {found}"))
                            .with_help(format!(
                                "time derivatives of vectors are `{}(v)` and `dt_N(v)`",
                                self.dt_frame
                            )),
                        );
                        ok = false;
                    }
                }
                if let Some(order) = args.get(2)
                    && derivative_order(order).is_none()
                {
                    let found = describe(order).unwrap_or_else(|| "an expression".into());
                    self.error(
                        Diagnostic::new(
                            "the derivative order must be a positive integer literal",
                            full_span(order),
                        )
                        .with_label(format!("found {found}")),
                    );
                    ok = false;
                }
                let inner = Ctx {
                    field_expected: matches!(args[0], Expr::Ident(_)),
                    ..ctx
                };
                let t = self.ty(&args[0], inner);
                if ok { t } else { None }
            }
            "dt_N" => {
                if !self.arity(func, args, span, &[1], "dt_N(v)") {
                    return None;
                }
                self.expect(&args[0], Ty::Vector, "the argument of `dt_N`", ctx)
            }
            n if n == self.dt_frame => {
                let form = format!("{n}(v)");
                if !self.arity(func, args, span, &[1], &form) {
                    return None;
                }
                if ctx.rates {
                    // The rate of a scalar (a field) in the dissipation.
                    return self.ty(&args[0], ctx);
                }
                let what = format!("the argument of `{n}`");
                self.expect(&args[0], Ty::Vector, &what, ctx)
            }
            "cross" | "dot" => {
                let form = format!("{name}(a, b)");
                if !self.arity(func, args, span, &[2], &form) {
                    return None;
                }
                let a = self.expect(
                    &args[0],
                    Ty::Vector,
                    &format!("the first argument of `{name}`"),
                    ctx,
                );
                let b = self.expect(
                    &args[1],
                    Ty::Vector,
                    &format!("the second argument of `{name}`"),
                    ctx,
                );
                a?;
                b?;
                Some(if name == "cross" {
                    Ty::Vector
                } else {
                    Ty::Scalar
                })
            }
            "at" => {
                if !self.arity(func, args, span, &[2], "at(f, p)") {
                    return None;
                }
                let _ = self.limit(&args[1], true, "the point of `at`");
                // The term table has no atom for a mode function at a fixed
                // point inside an integrand; point masses and the tip outputs
                // cover the uses so far.
                self.error(
                    Diagnostic::new("`at(f, p)` is not supported by the derivation yet", span)
                        .with_label("point evaluation inside an expression")
                        .with_help("use `point_mass m at p;` for a concentrated mass; tip outputs are generated"),
                );
                self.ty(&args[0], ctx)
            }
            "phi" => {
                if !self.arity(func, args, span, &[2], "phi(f, i)") {
                    return None;
                }
                let mut ok = true;
                if !ctx.hand {
                    self.error(
                        Diagnostic::new("`phi` is only allowed in hand-stated items", span)
                            .with_label("mode functions appear only in `check` or `use` items")
                            .with_help("elsewhere, use the field itself: the generator expands it in modes"),
                    );
                    ok = false;
                }
                match &args[0] {
                    Expr::Ident(f) => match self.syms.get(&f.text).copied() {
                        Some(Sym {
                            kind: Kind::Field(_),
                            ..
                        }) => {}
                        Some(sym) => {
                            let what = sym.kind.describe(&self.defs);
                            self.error(
                                Diagnostic::new(
                                    format!(
                                        "`phi` of `{}`, which is not an expanded field",
                                        f.text
                                    ),
                                    f.span,
                                )
                                .with_label(format!("`{}` is {what}", f.text)),
                            );
                            ok = false;
                        }
                        None => {
                            self.unknown_ident(
                                f,
                                Ctx {
                                    field_expected: true,
                                    ..ctx
                                },
                            );
                            ok = false;
                        }
                    },
                    other => {
                        self.error(
                            Diagnostic::new(
                                "the first argument of `phi` must be a field name",
                                full_span(other),
                            )
                            .with_label("expected an expanded field"),
                        );
                        ok = false;
                    }
                }
                match &args[1] {
                    Expr::Ident(i) if i.text == "i" => {}
                    other => {
                        let found = describe(other).unwrap_or_else(|| "an expression".into());
                        self.error(
                            Diagnostic::new(
                                "the second argument of `phi` must be the mode index `i`",
                                full_span(other),
                            )
                            .with_label(format!("expected `i`, found {found}")),
                        );
                        ok = false;
                    }
                }
                ok.then_some(Ty::Scalar)
            }
            _ => {
                for a in args {
                    let _ = self.ty(a, ctx);
                }
                if let Some(sym) = self.syms.get(name).copied() {
                    let what = sym.kind.describe(&self.defs);
                    self.error(
                        Diagnostic::new(format!("`{name}` is not a function"), func.span)
                            .with_label(format!("`{name}` is {what}"))
                            .with_help("multiplication is written with `*`"),
                    );
                    return None;
                }
                let mut builtins: Vec<&str> = BUILTINS.to_vec();
                builtins.insert(2, &self.dt_frame);
                let list: Vec<String> = builtins.iter().map(|b| format!("`{b}`")).collect();
                let mut label = format!("expected one of {}", list.join(", "));
                if let Some(s) = suggest(name, builtins.iter().copied()) {
                    label = format!("{label} (did you mean `{s}`?)");
                }
                self.error(
                    Diagnostic::new(format!("unknown function `{name}`"), func.span)
                        .with_label(label),
                );
                None
            }
        }
    }

    /// Requires `e` to be an expression of constants (and the spatial
    /// variable if `allow_var`); reports the first name that is not.
    fn limit(&mut self, e: &Expr, allow_var: bool, what: &str) -> bool {
        let var = &self.model.body.var.text;
        let allowed = if allow_var {
            format!("constants and `{var}`")
        } else {
            "constants".to_string()
        };
        self.only_names(
            e,
            what,
            &allowed,
            |k| matches!(k, Kind::Constant) || (allow_var && matches!(k, Kind::Variable)),
            true,
        )
    }

    /// Requires every name in `e` to be of a kind `ok` accepts (no calls);
    /// reports the first offender, leftmost first, as "`what` must be an
    /// expression of `allowed`", and an unknown name only if
    /// `report_unknown`.
    fn only_names(
        &mut self,
        e: &Expr,
        what: &str,
        allowed: &str,
        ok: impl Fn(Kind) -> bool,
        report_unknown: bool,
    ) -> bool {
        let mut stack = vec![e];
        while let Some(e) = stack.pop() {
            match e {
                Expr::Number { .. } => {}
                Expr::Neg { expr, .. } => stack.push(expr),
                Expr::Binary { lhs, rhs, .. } => {
                    // Visit left first, for the leftmost offender.
                    stack.push(rhs);
                    stack.push(lhs);
                }
                Expr::Call { func, span, .. } => {
                    self.error(
                        Diagnostic::new(
                            format!("{what} must be an expression of {allowed}"),
                            *span,
                        )
                        .with_label(format!("found a call to `{}`", func.text)),
                    );
                    return false;
                }
                Expr::Ident(n) => match self.syms.get(&n.text).map(|s| s.kind) {
                    Some(kind) if ok(kind) => {}
                    Some(kind) => {
                        let desc = kind.describe(&self.defs);
                        self.error(
                            Diagnostic::new(
                                format!("{what} must be an expression of {allowed}"),
                                n.span,
                            )
                            .with_label(format!("`{}` is {desc}", n.text)),
                        );
                        return false;
                    }
                    None if report_unknown => {
                        self.unknown_ident(n, Ctx::default());
                        return false;
                    }
                    None => {}
                },
            }
        }
        true
    }

    /// Whether `e` mentions a field, directly or through definitions.
    fn mentions_field(&self, e: &Expr, depth: usize) -> bool {
        if depth > MAX_LET_CHAIN * 8 {
            return false;
        }
        match e {
            Expr::Number { .. } => false,
            Expr::Ident(n) => match self.syms.get(&n.text).map(|s| s.kind) {
                Some(Kind::Field(_)) => true,
                Some(Kind::Def(j)) => self
                    .defs
                    .get(j)
                    .is_some_and(|d| self.mentions_field(d.value, depth + 1)),
                _ => false,
            },
            Expr::Neg { expr, .. } => self.mentions_field(expr, depth + 1),
            Expr::Binary { lhs, rhs, .. } => {
                self.mentions_field(lhs, depth + 1) || self.mentions_field(rhs, depth + 1)
            }
            Expr::Call { args, .. } => args.iter().any(|a| self.mentions_field(a, depth + 1)),
        }
    }

    /// Whether `e` contains a time derivative (`dt_A`, `dt_N`) of an
    /// expression of the fields, directly or through definitions.
    fn has_rate(&self, e: &Expr, depth: usize) -> bool {
        if depth > MAX_LET_CHAIN * 8 {
            return false;
        }
        match e {
            Expr::Number { .. } => false,
            Expr::Ident(n) => match self.syms.get(&n.text).map(|s| s.kind) {
                Some(Kind::Def(j)) => self
                    .defs
                    .get(j)
                    .is_some_and(|d| self.has_rate(d.value, depth + 1)),
                _ => false,
            },
            Expr::Neg { expr, .. } => self.has_rate(expr, depth + 1),
            Expr::Binary { lhs, rhs, .. } => {
                self.has_rate(lhs, depth + 1) || self.has_rate(rhs, depth + 1)
            }
            Expr::Call { func, args, .. } => {
                let is_dt = func.text == "dt_N" || func.text == self.dt_frame;
                args.iter().any(|a| {
                    (is_dt && self.mentions_field(a, depth + 1)) || self.has_rate(a, depth + 1)
                })
            }
        }
    }

    // ------------------------------------------------------------------
    // Derivative orders

    fn check_orders(&mut self) {
        let model = self.model;
        let body = &model.body;
        let mut roots: Vec<&Expr> = Vec::new();
        roots.extend(self.defs.iter().map(|d| d.value));
        roots.extend(body.density.iter());
        if let Some(Velocity::Given(e)) = &body.velocity {
            roots.push(e);
        }
        roots.extend(body.strain_energy.iter());
        roots.extend(body.dissipation.iter());
        roots.extend(body.hand_stated.iter().map(|h| &h.value));
        for r in roots {
            let mut out = Vec::new();
            self.demand(r, 0, None, &mut out, 0);
            for (field, order, via, site) in out {
                self.record_demand(field, order, via, site);
            }
        }
    }

    fn record_demand(&mut self, field: usize, order: u32, via: Option<String>, site: Option<Span>) {
        let Some(f) = self.model.body.fields.get(field) else {
            return;
        };
        let e = self
            .report
            .derivative_orders
            .entry(f.name.text.clone())
            .or_insert(0);
        *e = (*e).max(order);
        let Some(max) = (self.families)(&f.family.text) else {
            return;
        };
        if order <= u32::from(max) {
            return;
        }
        let Some(site) = site else { return };
        let key = (SourceSpan::from_span(site), field);
        if self.reported_orders.contains(&key) {
            return;
        }
        self.reported_orders.push(key);
        let through = via.map(|v| format!(" (through `{v}`)")).unwrap_or_default();
        self.error(
            Diagnostic::new(
                format!("derivative order too high for field `{}`", f.name.text),
                site,
            )
            .with_label(format!(
                "needs the {} x-derivative of `{}`{through}, but family `{}` supports at most {max}",
                ordinal(order),
                f.name.text,
                f.family.text
            )),
        );
    }

    /// Collects (field, order, via, site) for every field `e` depends on
    /// when differentiated `n` times; `site` is the outermost `d(...)` call.
    fn demand(
        &mut self,
        e: &Expr,
        n: u32,
        site: Option<Span>,
        out: &mut Vec<(usize, u32, Option<String>, Option<Span>)>,
        depth: usize,
    ) {
        if depth > MAX_LET_CHAIN * 8 {
            return;
        }
        match e {
            Expr::Number { .. } => {}
            Expr::Ident(name) => match self.syms.get(&name.text).map(|s| s.kind) {
                Some(Kind::Field(i)) => out.push((i, n, None, site)),
                Some(Kind::Def(j)) if n > 0 => {
                    for (f, o, via) in self.def_demands(j, n, depth + 1) {
                        let via = via.or_else(|| Some(self.defs[j].name.text.clone()));
                        out.push((f, o, via, site));
                    }
                }
                _ => {}
            },
            Expr::Neg { expr, .. } => self.demand(expr, n, site, out, depth + 1),
            Expr::Binary { lhs, rhs, .. } => {
                self.demand(lhs, n, site, out, depth + 1);
                self.demand(rhs, n, site, out, depth + 1);
            }
            Expr::Call { func, args, span } => match (func.text.as_str(), args.as_slice()) {
                ("d", [f, _]) | ("d", [f, _, _]) => {
                    let m = match args.get(2) {
                        Some(o) => match derivative_order(o) {
                            Some(m) => m,
                            None => return,
                        },
                        None => 1,
                    };
                    let site = site.or(Some(*span));
                    self.demand(f, n.saturating_add(m), site, out, depth + 1);
                }
                ("int", [a, b, f]) => {
                    let var = &self.model.body.var.text;
                    let nn = if mentions(a, var) || mentions(b, var) {
                        n.saturating_sub(1)
                    } else {
                        0
                    };
                    self.demand(f, nn, site, out, depth + 1);
                }
                ("at", [f, p]) => {
                    let var = &self.model.body.var.text;
                    let nn = if mentions(p, var) { n } else { 0 };
                    self.demand(f, nn, site, out, depth + 1);
                }
                ("phi", [f, _]) => self.demand(f, n, site, out, depth + 1),
                _ => {
                    for a in args {
                        self.demand(a, n, site, out, depth + 1);
                    }
                }
            },
        }
    }

    fn def_demands(&mut self, j: usize, n: u32, depth: usize) -> Vec<Demand> {
        if let Some(v) = self.memo.get(&(j, n)) {
            return v.clone();
        }
        if depth > MAX_LET_CHAIN {
            return Vec::new();
        }
        // Guard against cycles (already reported) while computing.
        self.memo.insert((j, n), Vec::new());
        let Some(value) = self.defs.get(j).map(|d| d.value) else {
            return Vec::new();
        };
        let mut out = Vec::new();
        self.demand(value, n, None, &mut out, depth + 1);
        let mut result: Vec<Demand> = Vec::new();
        for (f, o, via, _) in out {
            if let Some(r) = result.iter_mut().find(|r| r.0 == f) {
                if o > r.1 {
                    *r = (f, o, via);
                }
            } else {
                result.push((f, o, via));
            }
        }
        self.memo.insert((j, n), result.clone());
        result
    }
}

/// The order of `d(f, x, n)`: a positive integer literal.
fn derivative_order(e: &Expr) -> Option<u32> {
    match e {
        Expr::Number { num, den: 1, .. } if *num >= 1 => u32::try_from(*num).ok(),
        _ => None,
    }
}

/// Whether `e` mentions the name `var`.
fn mentions(e: &Expr, var: &str) -> bool {
    let mut stack = vec![e];
    while let Some(e) = stack.pop() {
        match e {
            Expr::Number { .. } => {}
            Expr::Ident(n) => {
                if n.text == var {
                    return true;
                }
            }
            Expr::Neg { expr, .. } => stack.push(expr),
            Expr::Binary { lhs, rhs, .. } => {
                stack.push(lhs);
                stack.push(rhs);
            }
            Expr::Call { args, .. } => stack.extend(args.iter()),
        }
    }
    false
}
