//! Scene specialization, a pure phase between derivation and emission.
//!
//! Given a derived system, a [`SceneSpec`] and the mode counts, it
//!
//! 1. drops every motion monomial that a zero signal (or the zero rate of a
//!    constant signal) annihilates, and every term left without one;
//! 2. removes fields with no modes;
//! 3. analyses the coupling graph of the surviving terms (field `b` *feeds*
//!    field `a` if a term of `a`'s equations multiplies `b`'s coordinates):
//!    a field is *excited* if it has surviving forcing, starts nonzero, or is
//!    fed by an excited field; it is *needed* if a wanted output reads it or
//!    it feeds a needed field. Only fields both excited and needed are kept.
//!
//! Constant signals with known values are folded later, when terms are
//! grouped by their time-varying factors ([`fold_monomial`]): the IR's
//! coefficients are exact rationals and cannot hold them.
//!
//! Everything dropped is listed with the reason, for the audit.

use crate::scene::{SceneSpec, SignalClass, ValueKind};
use kanegen_runtime::ir::{
    DerivedSystem, Domain, Integrand, Kernel, MotionMonomial, MotionPoly, Output, SignalRef, Term,
    WeightPoly,
};
use std::collections::BTreeSet;
use std::fmt::Write as _;

/// What kind of thing was dropped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DroppedKind {
    /// A motion monomial of a term that otherwise survives.
    Monomial,
    /// A whole term of an equation family.
    Term,
    /// A whole field (its equations and coordinates).
    Field,
    /// A whole output (not wanted).
    Output,
    /// A term of a wanted output.
    OutputTerm,
}

/// One thing the specialization left out, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Dropped {
    /// What kind of thing.
    pub kind: DroppedKind,
    /// The thing, rendered (e.g. `u2 equations: stiffness correction (-w1^2) * int rho u2_i u2_j`).
    pub what: String,
    /// Why it is not needed (e.g. `w1 is zero`).
    pub why: String,
}

/// The result of [`specialize`].
#[derive(Clone, Debug, PartialEq)]
pub struct Specialized {
    /// The pruned system: only kept fields (in the original order), their
    /// equation families with the surviving terms (every coordinate of which
    /// is a kept field), and the wanted outputs with their surviving terms.
    pub system: DerivedSystem,
    /// Mode count of each kept field, in the order of `system.fields`.
    pub modes: Vec<usize>,
    /// The scene it was specialized for.
    pub scene: SceneSpec,
    /// The scene's class of each of the model's signals, in the order of
    /// `system.signals`.
    pub signal_classes: Vec<SignalClass>,
    /// Everything left out, with reasons.
    pub dropped: Vec<Dropped>,
}

impl Specialized {
    /// Number of generalized coordinates kept (half the state dimension).
    #[must_use]
    pub fn coordinates(&self) -> usize {
        self.modes.iter().sum()
    }

    /// Whether every surviving motion factor is constant under the scene,
    /// i.e. the kernel is linear time-invariant.
    #[must_use]
    pub fn is_time_invariant(&self) -> bool {
        self.system.equations.iter().all(|e| {
            e.terms.iter().all(|t| {
                t.motion
                    .terms
                    .iter()
                    .all(|m| fold_monomial(m, &self.signal_classes).varying.is_empty())
            })
        })
    }
}

/// A problem with the inputs of [`specialize`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SpecializeError {
    /// The model has free rigid speeds, which specialization does not
    /// handle yet.
    #[error("model `{model}`: free speeds are not supported by specialize (free: {speeds})")]
    FreeSpeeds {
        /// Model.
        model: String,
        /// The free speeds' names.
        speeds: String,
    },
    /// A field has no mode count.
    #[error("no mode count given for field `{field}` of model `{model}` (fields: {fields})")]
    MissingModeCount {
        /// Model.
        model: String,
        /// Field.
        field: String,
        /// All fields.
        fields: String,
    },
    /// A mode count names a field the model lacks.
    #[error("mode count given for unknown field `{field}` of model `{model}` (fields: {fields})")]
    UnknownField {
        /// Model.
        model: String,
        /// Field.
        field: String,
        /// All fields.
        fields: String,
    },
    /// A scene wants an output the model lacks.
    #[error("scene `{scene}` wants unknown output `{output}` (model `{model}` has: {outputs})")]
    UnknownOutput {
        /// Scene.
        scene: String,
        /// Model.
        model: String,
        /// Output.
        output: String,
        /// All outputs.
        outputs: String,
    },
    /// A scene says an unknown field starts nonzero.
    #[error(
        "scene `{scene}` says unknown field `{field}` starts nonzero (model `{model}` has: {fields})"
    )]
    UnknownInitialField {
        /// Scene.
        scene: String,
        /// Model.
        model: String,
        /// Field.
        field: String,
        /// All fields.
        fields: String,
    },
    /// A scene classifies a signal the model lacks.
    #[error(
        "scene `{scene}` names unknown motion signal `{signal}` (model `{model}` has: {signals})"
    )]
    UnknownSignal {
        /// Scene.
        scene: String,
        /// Model.
        model: String,
        /// The signal named.
        signal: String,
        /// The model's signals.
        signals: String,
    },
    /// A motion factor of the derived system refers to a signal position
    /// beyond its signal list (a malformed term table).
    #[error(
        "model `{model}`: a motion factor refers to signal {signal}, but it has {count} signals"
    )]
    SignalOutOfRange {
        /// Model.
        model: String,
        /// The position.
        signal: u8,
        /// Number of signals.
        count: usize,
    },
}

/// A motion monomial with the scene's known values folded in.
#[derive(Clone, Debug, PartialEq)]
pub struct FoldedMonomial {
    /// Coefficient including the known signal values.
    pub coeff: f64,
    /// Factors that are constant run-time parameters (sorted).
    pub parameters: Vec<(SignalRef, u32)>,
    /// Factors read from the motion source at run time (sorted).
    pub varying: Vec<(SignalRef, u32)>,
}

/// Fold the scene's known signal values into a monomial; `classes` are the
/// scene's classes of the model's signals, in the model's order
/// ([`SceneSpec::classes`], [`Specialized::signal_classes`]); a signal
/// beyond them counts as time-varying. A monomial with a zero factor folds
/// to coefficient `0.0`.
#[must_use]
pub fn fold_monomial(m: &MotionMonomial, classes: &[SignalClass]) -> FoldedMonomial {
    let mut out = FoldedMonomial {
        coeff: m.coeff.to_f64(),
        parameters: Vec::new(),
        varying: Vec::new(),
    };
    for (s, p) in &m.factors {
        let class = class_at(classes, s);
        if class.is_zero(s.derivative) {
            out.coeff = 0.0;
            continue;
        }
        match class.value_kind(s.derivative) {
            ValueKind::Known(v) => out.coeff *= v.powi(*p as i32),
            ValueKind::Parameter => out.parameters.push((s.clone(), *p)),
            ValueKind::Varying => out.varying.push((s.clone(), *p)),
        }
    }
    out
}

fn class_at(classes: &[SignalClass], s: &SignalRef) -> SignalClass {
    classes
        .get(usize::from(s.signal))
        .copied()
        .unwrap_or(SignalClass::TimeVarying)
}

/// Name of a signal reference for code and audits: `w3`, or `dw3` for its
/// rate (`signal7` for a position beyond `signals`).
#[must_use]
pub fn signal_name(signals: &[String], s: &SignalRef) -> String {
    let base = signals
        .get(s.signal as usize)
        .cloned()
        .unwrap_or_else(|| format!("signal{}", s.signal));
    match s.derivative {
        0 => base,
        1 => format!("d{base}"),
        d => format!("d{d}{base}"),
    }
}

/// Render a motion polynomial (`-w1^2 + dw3`); `1` for the empty product.
#[must_use]
pub fn render_motion(poly: &MotionPoly, signals: &[String]) -> String {
    if poly.terms.is_empty() {
        return "0".into();
    }
    let mut s = String::new();
    for (k, m) in poly.terms.iter().enumerate() {
        let neg = m.coeff.num < 0;
        if k == 0 {
            if neg {
                s.push('-');
            }
        } else {
            s.push_str(if neg { " - " } else { " + " });
        }
        let c = kanegen_runtime::ir::Rational::new(m.coeff.num.abs(), m.coeff.den);
        let mut parts: Vec<String> = Vec::new();
        if c != kanegen_runtime::ir::Rational::ONE || m.factors.is_empty() {
            parts.push(c.to_string());
        }
        for (f, p) in &m.factors {
            let n = signal_name(signals, f);
            parts.push(if *p == 1 { n } else { format!("{n}^{p}") });
        }
        s.push_str(&parts.join(" "));
    }
    s
}

fn render_weight(w: &WeightPoly) -> String {
    if w.terms.is_empty() {
        return "0".into();
    }
    let mut s = String::new();
    for (k, m) in w.terms.iter().enumerate() {
        let neg = m.coeff.num < 0;
        if k == 0 {
            if neg {
                s.push('-');
            }
        } else {
            s.push_str(if neg { " - " } else { " + " });
        }
        let c = kanegen_runtime::ir::Rational::new(m.coeff.num.abs(), m.coeff.den);
        let power = |n: &str, p: u32| {
            if p == 1 {
                n.to_string()
            } else {
                format!("{n}^{p}")
            }
        };
        // Constants with negative powers divide: `x/L`, `EA/(2 L)`.
        let den: Vec<String> = m
            .constants
            .iter()
            .filter(|(_, p)| *p < 0)
            .map(|(n, p)| power(n, p.unsigned_abs()))
            .collect();
        let mut parts: Vec<String> = Vec::new();
        let mut bottom: Vec<String> = Vec::new();
        if den.is_empty() {
            if c != kanegen_runtime::ir::Rational::ONE || (m.x_power == 0 && m.constants.is_empty())
            {
                parts.push(c.to_string());
            }
        } else {
            if c.num != 1 {
                parts.push(c.num.to_string());
            }
            if c.den != 1 {
                bottom.push(c.den.to_string());
            }
        }
        bottom.extend(den);
        for (n, p) in m.constants.iter().filter(|(_, p)| *p > 0) {
            parts.push(power(n, p.unsigned_abs()));
        }
        match m.x_power {
            0 => {}
            p => parts.push(power("x", p)),
        }
        if parts.is_empty() {
            parts.push("1".into());
        }
        s.push_str(&parts.join(" "));
        match bottom.len() {
            0 => {}
            1 => s.push_str(&format!("/{}", bottom[0])),
            _ => s.push_str(&format!("/({})", bottom.join(" "))),
        }
    }
    s
}

fn render_integrand(ig: &Integrand) -> String {
    let mut parts: Vec<String> = Vec::new();
    let w = render_weight(&ig.weight);
    if ig.weight.terms.len() > 1 {
        parts.push(format!("({w})"));
    } else if w != "1" {
        parts.push(w);
    }
    for m in &ig.modes {
        let idx = m.index.name();
        parts.push(format!(
            "{}{}_{idx}",
            m.field,
            "'".repeat(m.derivative as usize)
        ));
    }
    for n in &ig.nested {
        parts.push(format!("int_0^x[{}]", render_integrand(n)));
    }
    if parts.is_empty() {
        "1".into()
    } else {
        parts.join(" ")
    }
}

/// Render a kernel compactly: `int rho u2_i u2_j` or `[u2_i]@x=L`.
#[must_use]
pub fn render_kernel(k: &Kernel) -> String {
    match &k.domain {
        Domain::Integral => format!("int {}", render_integrand(&k.integrand)),
        Domain::Point { at } => format!(
            "[{}]@x={}",
            render_integrand(&k.integrand),
            render_weight(at)
        ),
    }
}

/// Render a term of field `field`'s equations.
#[must_use]
pub fn render_term(field: &str, t: &Term, signals: &[String]) -> String {
    let mut s = format!("{field} equations: {} ", t.kind.label());
    let _ = write!(s, "({})", render_motion(&t.motion, signals));
    let _ = write!(s, " * {}", render_kernel(&t.kernel));
    for c in t.factors() {
        let _ = write!(s, " * {}{}", "d".repeat(c.order as usize), c.field);
        if c.order > 0 {
            s.push_str(&format!(
                "/dt{}",
                if c.order > 1 {
                    format!("^{}", c.order)
                } else {
                    String::new()
                }
            ));
        }
    }
    s
}

fn zero_reason(classes: &[SignalClass], signals: &[String], m: &MotionMonomial) -> Option<String> {
    for (s, _) in &m.factors {
        let class = class_at(classes, s);
        if class.is_zero(s.derivative) {
            let base = signal_name(
                signals,
                &SignalRef {
                    signal: s.signal,
                    derivative: 0,
                },
            );
            return Some(match (class, s.derivative) {
                (SignalClass::Zero, _) => format!("{base} is zero"),
                (SignalClass::Constant(_), _) => format!("d{base} is zero ({base} is constant)"),
                _ => format!("{} is zero", signal_name(signals, s)),
            });
        }
    }
    None
}

/// Specialize `system` to `scene` with `modes[k]` modes for field `k`.
///
/// `modes` pairs field names with counts; every field must appear.
///
/// # Errors
/// Unknown or missing fields in `modes`, unknown signals, outputs or fields
/// in the scene, a motion factor beyond the model's signals.
pub fn specialize(
    system: &DerivedSystem,
    scene: &SceneSpec,
    modes: &[(String, usize)],
) -> Result<Specialized, SpecializeError> {
    let field_names: Vec<&str> = system.fields.iter().map(|f| f.name.as_str()).collect();
    let fields_list = field_names.join(", ");
    if let Some(signal) = scene.unknown_signals(&system.signals).into_iter().next() {
        return Err(SpecializeError::UnknownSignal {
            scene: scene.name.clone(),
            model: system.model.clone(),
            signal,
            signals: system.signals.join(", "),
        });
    }
    let count = system.signals.len();
    for eq in &system.equations {
        for t in &eq.terms {
            for m in &t.motion.terms {
                if let Some((s, _)) = m
                    .factors
                    .iter()
                    .find(|(s, _)| usize::from(s.signal) >= count)
                {
                    return Err(SpecializeError::SignalOutOfRange {
                        model: system.model.clone(),
                        signal: s.signal,
                        count,
                    });
                }
            }
        }
    }
    let mut classes = scene.classes(&system.signals);
    // A free speed is a state: never known, whatever the scene says.
    for fs in &system.free_speeds {
        if let Some(c) = classes.get_mut(usize::from(fs.signal)) {
            *c = SignalClass::TimeVarying;
        }
    }
    let free_names = kanegen_runtime::ir::free_speed_names(system);
    let free_angles: Vec<&str> = system
        .free_speeds
        .iter()
        .map(|f| f.angle.as_str())
        .collect();
    for (f, _) in modes {
        if !field_names.contains(&f.as_str()) {
            return Err(SpecializeError::UnknownField {
                model: system.model.clone(),
                field: f.clone(),
                fields: fields_list,
            });
        }
    }
    let mut counts = Vec::new();
    for f in &field_names {
        match modes.iter().find(|(n, _)| n == f) {
            Some((_, c)) => counts.push(*c),
            None => {
                return Err(SpecializeError::MissingModeCount {
                    model: system.model.clone(),
                    field: (*f).to_string(),
                    fields: fields_list,
                });
            }
        }
    }
    for o in &scene.outputs {
        if !system.outputs.iter().any(|x| &x.name == o)
            && !free_names.contains(o)
            && !free_angles.contains(&o.as_str())
        {
            return Err(SpecializeError::UnknownOutput {
                scene: scene.name.clone(),
                model: system.model.clone(),
                output: o.clone(),
                outputs: system
                    .outputs
                    .iter()
                    .map(|o| o.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
    }
    for f in &scene.initially_nonzero {
        if f != "*" && !field_names.contains(&f.as_str()) {
            return Err(SpecializeError::UnknownInitialField {
                scene: scene.name.clone(),
                model: system.model.clone(),
                field: f.clone(),
                fields: fields_list,
            });
        }
    }

    let signals = &system.signals;
    let mut dropped = Vec::new();
    let nf = system.fields.len();
    // Nodes of the coupling graph: the fields, then the free speeds (whose
    // equations are kept whatever the scene: the speed is a state).
    let nn = nf + free_names.len();
    let index_of = |name: &str| {
        field_names
            .iter()
            .position(|f| *f == name)
            .or_else(|| free_names.iter().position(|f| f == name).map(|k| nf + k))
    };
    // The node of a free speed's signal, if the signal is one.
    let free_node = |signal: u8| {
        system
            .free_speeds
            .iter()
            .position(|f| f.signal == signal)
            .map(|k| nf + k)
    };

    // Fields without modes (a free speed always has its one row).
    let mut has_modes: Vec<bool> = counts.iter().map(|c| *c > 0).collect();
    has_modes.resize(nn, true);
    for (k, f) in system.fields.iter().enumerate() {
        if !has_modes[k] {
            dropped.push(Dropped {
                kind: DroppedKind::Field,
                what: format!("field {}", f.name),
                why: "its mode count is 0".into(),
            });
        }
    }

    // 1. Motion substitution, term by term.
    let mut families: Vec<Vec<Term>> = vec![Vec::new(); nn];
    for eq in &system.equations {
        let Some(a) = index_of(&eq.field) else {
            continue;
        };
        if !has_modes[a] {
            continue;
        }
        for t in &eq.terms {
            if let Some(c) = t
                .factors()
                .find(|c| index_of(&c.field).is_some_and(|b| !has_modes[b]))
            {
                dropped.push(Dropped {
                    kind: DroppedKind::Term,
                    what: render_term(&eq.field, t, signals),
                    why: format!("field {} has no modes", c.field),
                });
                continue;
            }
            let mut kept = Vec::new();
            let mut reasons = Vec::new();
            for m in &t.motion.terms {
                match zero_reason(&classes, signals, m) {
                    Some(r) => reasons.push((m.clone(), r)),
                    None => kept.push(m.clone()),
                }
            }
            if kept.is_empty() {
                let why = reasons
                    .iter()
                    .map(|(_, r)| r.as_str())
                    .collect::<BTreeSet<_>>();
                dropped.push(Dropped {
                    kind: DroppedKind::Term,
                    what: render_term(&eq.field, t, signals),
                    why: format!(
                        "its motion factor vanishes: {}",
                        why.into_iter().collect::<Vec<_>>().join("; ")
                    ),
                });
                continue;
            }
            for (m, r) in &reasons {
                dropped.push(Dropped {
                    kind: DroppedKind::Monomial,
                    what: format!(
                        "{} from {}",
                        render_motion(
                            &MotionPoly {
                                terms: vec![m.clone()]
                            },
                            signals
                        ),
                        render_term(&eq.field, t, signals)
                    ),
                    why: r.clone(),
                });
            }
            let mut t = t.clone();
            t.motion = MotionPoly { terms: kept };
            families[a].push(t);
        }
    }

    // 2. Coupling graph: a term of field a's equations multiplying the
    // coordinates of fields b, c, ... (one for a linear term, up to three
    // for a product) excites a once all of b, c, ... are excited: a product
    // with one factor identically zero vanishes. The excited set is the
    // least fixed point, so a field whose every term needs itself (or
    // another resting field) stays at rest, as in the linear case.
    // A free speed's value in a motion factor is a state factor like a
    // coordinate: a node of its own, always excited (it is a state that may
    // start nonzero) and always needed (its equation is kept).
    let mut forced = vec![false; nn];
    // (a, the other factor fields) per coordinate term.
    let mut couplings: Vec<(usize, BTreeSet<usize>)> = Vec::new();
    for (a, terms) in families.iter().enumerate() {
        for t in terms {
            let mut fs: BTreeSet<usize> = t.factors().filter_map(|c| index_of(&c.field)).collect();
            for m in &t.motion.terms {
                fs.extend(m.factors.iter().filter_map(|(s, _)| free_node(s.signal)));
            }
            if t.coordinate.is_none() {
                forced[a] = true;
                if fs.is_empty() {
                    continue;
                }
            }
            couplings.push((a, fs));
        }
    }
    let mut excited: Vec<bool> = (0..nn)
        .map(|a| a >= nf || (has_modes[a] && (forced[a] || scene.starts_nonzero(field_names[a]))))
        .collect();
    loop {
        let mut changed = false;
        for (a, fs) in &couplings {
            if has_modes[*a] && !excited[*a] && fs.iter().all(|b| excited[*b]) {
                excited[*a] = true;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    // feeds[b] = fields a whose equations multiply b's coordinates in a term
    // that can be nonzero (all its factor fields excited).
    let mut feeds = vec![BTreeSet::new(); nn];
    for (a, fs) in &couplings {
        if fs.iter().all(|b| excited[*b]) {
            for &b in fs {
                if b != *a {
                    feeds[b].insert(*a);
                }
            }
        }
    }

    // Wanted outputs and the fields they read (terms on excited fields only).
    let mut needed: Vec<bool> = (0..nn).map(|a| a >= nf).collect();
    for o in &system.outputs {
        if !scene.wants_output(&o.name) {
            continue;
        }
        for ot in &o.terms {
            let idx: Vec<Option<usize>> =
                ot.coordinates.iter().map(|c| index_of(&c.field)).collect();
            if idx.iter().all(|b| b.is_some_and(|b| excited[b])) {
                for b in idx.into_iter().flatten() {
                    needed[b] = true;
                }
            }
        }
    }
    let mut stack: Vec<usize> = (0..nn).filter(|a| needed[*a]).collect();
    while let Some(a) = stack.pop() {
        for b in 0..nn {
            if feeds[b].contains(&a) && !needed[b] {
                needed[b] = true;
                stack.push(b);
            }
        }
    }
    let keep: Vec<bool> = (0..nn)
        .map(|a| has_modes[a] && excited[a] && needed[a])
        .collect();
    let field_reason = |b: usize| -> String {
        if !has_modes[b] {
            format!("field {} has no modes", field_names[b])
        } else if !excited[b] {
            format!("field {} is never excited", field_names[b])
        } else {
            format!("field {} is not needed", field_names[b])
        }
    };
    for a in 0..nf {
        if !has_modes[a] || keep[a] {
            continue;
        }
        let why = if !excited[a] {
            "nothing excites it: no forcing survives, it starts at rest, and no excited field feeds it"
                .to_string()
        } else {
            "no wanted output reads it, and it feeds no field that one reads".to_string()
        };
        dropped.push(Dropped {
            kind: DroppedKind::Field,
            what: format!(
                "field {} ({} coordinates, {} terms in its equations)",
                field_names[a],
                counts[a],
                families[a].len()
            ),
            why,
        });
    }

    // 3. The pruned system.
    let mut equations = Vec::new();
    for eq in &system.equations {
        let Some(a) = index_of(&eq.field) else {
            continue;
        };
        if !keep[a] {
            continue;
        }
        let mut terms = Vec::new();
        for t in &families[a] {
            if let Some(b) = t
                .factors()
                .filter_map(|c| index_of(&c.field))
                .find(|b| !keep[*b])
            {
                dropped.push(Dropped {
                    kind: DroppedKind::Term,
                    what: render_term(&eq.field, t, signals),
                    why: field_reason(b),
                });
                continue;
            }
            terms.push(t.clone());
        }
        equations.push(kanegen_runtime::ir::EquationFamily {
            field: eq.field.clone(),
            terms,
        });
    }
    let mut outputs = Vec::new();
    for o in &system.outputs {
        if !scene.wants_output(&o.name) {
            dropped.push(Dropped {
                kind: DroppedKind::Output,
                what: format!("output {}", o.name),
                why: "not wanted by the scene".into(),
            });
            continue;
        }
        let mut terms = Vec::new();
        for ot in &o.terms {
            let lost = ot
                .coordinates
                .iter()
                .filter_map(|c| index_of(&c.field))
                .find(|b| !keep[*b]);
            match lost {
                Some(b) => dropped.push(Dropped {
                    kind: DroppedKind::OutputTerm,
                    what: format!(
                        "output {}: {} * {}",
                        o.name,
                        render_kernel(&ot.kernel),
                        ot.coordinates
                            .iter()
                            .map(|c| c.field.as_str())
                            .collect::<Vec<_>>()
                            .join(" * ")
                    ),
                    why: format!("identically zero: {}", field_reason(b)),
                }),
                None => terms.push(ot.clone()),
            }
        }
        outputs.push(Output {
            name: o.name.clone(),
            terms,
        });
    }
    let fields = system
        .fields
        .iter()
        .enumerate()
        .filter(|(k, _)| keep[*k])
        .map(|(_, f)| f.clone())
        .collect();
    let modes = (0..nf).filter(|k| keep[*k]).map(|k| counts[k]).collect();
    Ok(Specialized {
        system: DerivedSystem {
            model: system.model.clone(),
            constants: system.constants.clone(),
            signals: system.signals.clone(),
            fields,
            domain_upper: system.domain_upper.clone(),
            equations,
            outputs,
            order: system.order,
            free_speeds: system.free_speeds.clone(),
            inputs: system.inputs.clone(),
        },
        modes,
        scene: scene.clone(),
        signal_classes: classes,
        dropped,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::scene::seed_scenes;
    use kanegen_runtime::ir::TermKind;
    use kanegen_runtime::ir::*;

    #[test]
    fn weights_with_negative_powers_render_as_fractions() {
        assert_eq!(render_weight(&w(1, 1, &[("L", -1)])), "x/L");
        assert_eq!(
            render_weight(&w(-3, 0, &[("EA", 1), ("L", -2)])),
            "-3 EA/L^2"
        );
        let mut half = w(1, 0, &[("L", -1), ("rho", 1)]);
        half.terms[0].coeff = Rational::new(1, 2);
        assert_eq!(render_weight(&half), "rho/(2 L)");
        assert_eq!(render_weight(&w(2, 0, &[("L", 2)])), "2 L^2");
    }

    fn w(coeff: i64, x: u32, consts: &[(&str, i32)]) -> WeightPoly {
        WeightPoly {
            terms: vec![WeightMonomial {
                coeff: Rational::new(coeff, 1),
                x_power: x,
                constants: consts.iter().map(|(c, p)| ((*c).to_string(), *p)).collect(),
            }],
        }
    }
    fn mode(f: &str, idx: Index, d: u8) -> ModeFactor {
        ModeFactor {
            field: f.into(),
            index: idx,
            derivative: d,
        }
    }
    fn integral(weight: WeightPoly, modes: Vec<ModeFactor>) -> Kernel {
        Kernel {
            domain: Domain::Integral,
            integrand: Integrand {
                weight,
                modes,
                nested: vec![],
            },
        }
    }
    fn mono(c: i64, f: &[(u8, u8, u32)]) -> MotionMonomial {
        MotionMonomial {
            coeff: Rational::new(c, 1),
            factors: f
                .iter()
                .map(|(s, d, p)| {
                    (
                        SignalRef {
                            signal: *s,
                            derivative: *d,
                        },
                        *p,
                    )
                })
                .collect(),
        }
    }
    fn poly(m: Vec<MotionMonomial>) -> MotionPoly {
        MotionPoly { terms: m }
    }
    fn term(kind: TermKind, coord: Option<(&str, u8)>, motion: MotionPoly, kernel: Kernel) -> Term {
        Term {
            kind,
            coordinate: coord.map(|(f, o)| CoordRef {
                field: f.into(),
                order: o,
            }),
            products: Vec::new(),
            motion,
            kernel,
        }
    }

    /// A hand-built planar CL beam: axial u1 and bending u2 in the a1-a2
    /// plane, with the w3 / dw3 / v couplings of physics.md section 3.
    pub(crate) fn planar_cl() -> DerivedSystem {
        let rho = || w(1, 0, &[("rho", 1)]);
        let m11 = || {
            integral(
                rho(),
                vec![mode("u1", Index::I, 0), mode("u1", Index::J, 0)],
            )
        };
        let m22 = || {
            integral(
                rho(),
                vec![mode("u2", Index::I, 0), mode("u2", Index::J, 0)],
            )
        };
        let m12 = || {
            integral(
                rho(),
                vec![mode("u1", Index::I, 0), mode("u2", Index::J, 0)],
            )
        };
        let m21 = || {
            integral(
                rho(),
                vec![mode("u2", Index::I, 0), mode("u1", Index::J, 0)],
            )
        };
        let one = || poly(vec![mono(1, &[])]);
        let fields = vec![
            FieldInfo {
                name: "u1".into(),
                family: "axial".into(),
                count: "mu1".into(),
                direction: Some(0),
                max_derivative: 1,
            },
            FieldInfo {
                name: "u2".into(),
                family: "bending".into(),
                count: "mu2".into(),
                direction: Some(1),
                max_derivative: 2,
            },
        ];
        let u1 = vec![
            term(TermKind::Mass, Some(("u1", 2)), one(), m11()),
            term(
                TermKind::Gyroscopic,
                Some(("u2", 1)),
                poly(vec![mono(-2, &[(2, 0, 1)])]),
                m12(),
            ),
            term(
                TermKind::Stiffness,
                Some(("u1", 0)),
                one(),
                integral(
                    w(1, 0, &[("EA", 1)]),
                    vec![mode("u1", Index::I, 1), mode("u1", Index::J, 1)],
                ),
            ),
            term(
                TermKind::StiffnessCorrection,
                Some(("u1", 0)),
                poly(vec![mono(-1, &[(2, 0, 2)])]),
                m11(),
            ),
            term(
                TermKind::StiffnessCorrection,
                Some(("u2", 0)),
                poly(vec![mono(-1, &[(2, 1, 1)])]),
                m12(),
            ),
            term(
                TermKind::Forcing,
                None,
                poly(vec![mono(1, &[(2, 0, 2)])]),
                integral(w(1, 1, &[("rho", 1)]), vec![mode("u1", Index::I, 0)]),
            ),
            term(
                TermKind::Forcing,
                None,
                poly(vec![
                    mono(-1, &[(3, 1, 1)]),
                    mono(1, &[(2, 0, 1), (4, 0, 1)]),
                ]),
                integral(rho(), vec![mode("u1", Index::I, 0)]),
            ),
        ];
        let u2 = vec![
            term(TermKind::Mass, Some(("u2", 2)), one(), m22()),
            term(
                TermKind::Gyroscopic,
                Some(("u1", 1)),
                poly(vec![mono(2, &[(2, 0, 1)])]),
                m21(),
            ),
            term(
                TermKind::Stiffness,
                Some(("u2", 0)),
                one(),
                integral(
                    w(1, 0, &[("EIzz", 1)]),
                    vec![mode("u2", Index::I, 2), mode("u2", Index::J, 2)],
                ),
            ),
            term(
                TermKind::StiffnessCorrection,
                Some(("u2", 0)),
                poly(vec![mono(-1, &[(0, 0, 2)]), mono(-1, &[(2, 0, 2)])]),
                m22(),
            ),
            term(
                TermKind::StiffnessCorrection,
                Some(("u1", 0)),
                poly(vec![mono(1, &[(2, 1, 1)])]),
                m21(),
            ),
            term(
                TermKind::Forcing,
                None,
                poly(vec![mono(-1, &[(2, 1, 1)])]),
                integral(w(1, 1, &[("rho", 1)]), vec![mode("u2", Index::I, 0)]),
            ),
            term(
                TermKind::Forcing,
                None,
                poly(vec![
                    mono(-1, &[(4, 1, 1)]),
                    mono(-1, &[(2, 0, 1), (3, 0, 1)]),
                ]),
                integral(rho(), vec![mode("u2", Index::I, 0)]),
            ),
        ];
        let tip = |f: &str| Output {
            name: format!("tip_{f}"),
            terms: vec![OutputTerm {
                coordinates: vec![CoordRef {
                    field: f.into(),
                    order: 0,
                }],
                kernel: Kernel {
                    domain: Domain::Point {
                        at: w(1, 0, &[("L", 1)]),
                    },
                    integrand: Integrand {
                        weight: w(1, 0, &[]),
                        modes: vec![mode(f, Index::I, 0)],
                        nested: vec![],
                    },
                },
            }],
        };
        DerivedSystem {
            model: "planar_cl".into(),
            constants: ["L", "rho", "EA", "EIzz"]
                .iter()
                .map(|s| (*s).to_string())
                .collect(),
            signals: crate::scene::SIGNAL_NAMES
                .iter()
                .map(|s| (*s).to_string())
                .collect(),
            fields,
            domain_upper: w(1, 0, &[("L", 1)]),
            equations: vec![
                EquationFamily {
                    field: "u1".into(),
                    terms: u1,
                },
                EquationFamily {
                    field: "u2".into(),
                    terms: u2,
                },
            ],
            outputs: vec![tip("u1"), tip("u2")],
            order: 1,
            free_speeds: Vec::new(),
            inputs: Vec::new(),
        }
    }

    fn modes() -> Vec<(String, usize)> {
        vec![("u1".into(), 2), ("u2".into(), 3)]
    }

    fn kept(s: &Specialized) -> Vec<&str> {
        s.system.fields.iter().map(|f| f.name.as_str()).collect()
    }

    #[test]
    fn full_scene_keeps_everything() {
        let sys = planar_cl();
        let s = specialize(&sys, &SceneSpec::full(), &modes()).unwrap();
        assert_eq!(s.system, sys);
        assert!(s.dropped.is_empty());
        assert!(!s.is_time_invariant());
    }

    #[test]
    fn seed_scenes_on_planar_cl() {
        let sys = planar_cl();
        let seeds = seed_scenes();
        // spin-up: u1 and u2 coupled, both kept.
        let s = specialize(&sys, &seeds[0], &modes()).unwrap();
        assert_eq!(kept(&s), ["u1", "u2"]);
        // axial rotation: no axial coordinates.
        let s = specialize(&sys, &seeds[1], &modes()).unwrap();
        assert_eq!(kept(&s), ["u2"]);
        assert!(s.is_time_invariant());
        assert!(
            s.dropped
                .iter()
                .any(|d| d.kind == DroppedKind::Field && d.what.starts_with("field u1"))
        );
        // lateral translation: only u2.
        let s = specialize(&sys, &seeds[3], &modes()).unwrap();
        assert_eq!(kept(&s), ["u2"]);
        // axial acceleration: u1 forced (kept, tip_u1 wanted); time-invariant.
        let s = specialize(&sys, &seeds[2], &modes()).unwrap();
        assert_eq!(kept(&s), ["u1", "u2"]);
        assert!(s.is_time_invariant());
        // ... but if only tip_u2 is wanted, u1 goes.
        let sc = seeds[2].clone().outputs(&["tip_u2"]);
        let s = specialize(&sys, &sc, &modes()).unwrap();
        assert_eq!(kept(&s), ["u2"]);
        assert!(s.dropped.iter().any(|d| d.why.contains("no wanted output")));
    }

    #[test]
    fn errors() {
        let sys = planar_cl();
        let e = specialize(&sys, &SceneSpec::full(), &[("u1".into(), 1)]).unwrap_err();
        assert!(
            e.to_string().contains("no mode count given for field `u2`"),
            "{e}"
        );
        let e = specialize(&sys, &SceneSpec::full().outputs(&["tip_u9"]), &modes()).unwrap_err();
        assert!(e.to_string().contains("unknown output `tip_u9`"), "{e}");
        let scene = SceneSpec::at_rest("typo").signal("w4", SignalClass::TimeVarying);
        let e = specialize(&sys, &scene, &modes()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "scene `typo` names unknown motion signal `w4` (model `planar_cl` has: w1, w2, w3, v1, v2, v3)"
        );
        let mut bad = sys.clone();
        bad.signals.truncate(2);
        let e = specialize(&bad, &SceneSpec::full(), &modes()).unwrap_err();
        assert!(
            matches!(e, SpecializeError::SignalOutOfRange { count: 2, .. }),
            "{e}"
        );
    }

    #[test]
    fn zero_modes_drop_field() {
        let sys = planar_cl();
        let s = specialize(
            &sys,
            &SceneSpec::full(),
            &[("u1".into(), 0), ("u2".into(), 2)],
        )
        .unwrap();
        assert_eq!(kept(&s), ["u2"]);
        assert_eq!(s.modes, [2]);
    }
}
