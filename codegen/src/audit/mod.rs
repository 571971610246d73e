//! The `audit` phase: the derived equations rendered for a person (Markdown
//! with LaTeX math, LaTeX, plain text) and for a tool (JSON of the term
//! table, whose schema is documented in [`crate::ir`]).
//!
//! The audit is organized the way a hand derivation is checked: kinematics
//! (displacement, velocity, partial velocities, acceleration), then each
//! equation family grouped by term kind (mass, gyroscopic, stiffness,
//! stiffness correction, forcing), each term as motion factor × spatial
//! kernel × coordinate, so a misprint (an `M^{22}` where `M^{12}` belongs)
//! is a visible, single-line difference.

pub mod notation;

use crate::Derivation;
use crate::ast::HandMode;
use crate::derive::Names;
use crate::ir::{Domain, EquationFamily, Kernel, Term, TermKind};
use notation::Style;
use std::fmt::Write as _;

/// Output formats of the audit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// Markdown with `$...$` LaTeX math.
    Markdown,
    /// A LaTeX fragment.
    Latex,
    /// The term table as JSON.
    Json,
    /// Plain text.
    Text,
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Format, String> {
        match s {
            "markdown" | "md" => Ok(Format::Markdown),
            "latex" | "tex" => Ok(Format::Latex),
            "json" => Ok(Format::Json),
            "text" | "txt" => Ok(Format::Text),
            other => Err(format!(
                "unknown audit format `{other}`: expected markdown, latex, json or text"
            )),
        }
    }
}

fn style(f: Format) -> Style {
    if matches!(f, Format::Text) {
        Style::Text
    } else {
        Style::Latex
    }
}

fn math(f: Format, s: &str) -> String {
    match f {
        Format::Markdown => format!("${s}$"),
        Format::Latex => format!("\\({s}\\)"),
        _ => s.to_string(),
    }
}

fn heading(out: &mut String, f: Format, level: usize, text: &str) {
    match f {
        Format::Markdown => {
            let _ = writeln!(out, "{} {text}\n", "#".repeat(level));
        }
        Format::Latex => {
            let cmd =
                ["section*", "subsection*", "subsubsection*", "paragraph"][level.clamp(1, 4) - 1];
            let _ = writeln!(out, "\\{cmd}{{{}}}\n", text.replace('`', ""));
        }
        _ => {
            let _ = writeln!(
                out,
                "{text}\n{}\n",
                if level == 1 { "=" } else { "-" }.repeat(text.len())
            );
        }
    }
}

fn item(out: &mut String, f: Format, text: &str) {
    match f {
        Format::Latex => {
            let _ = writeln!(out, "{text}\n");
        }
        _ => {
            let _ = writeln!(out, "- {text}");
        }
    }
}

fn direction_name(names: &Names, field: &str) -> String {
    names
        .fields
        .iter()
        .find(|m| m.name == field)
        .and_then(|m| m.direction)
        .map_or_else(|| field.to_string(), |d| (d + 1).to_string())
}

/// The kernel in the paper's notation where one exists (`M^{ab}_{ij}` for
/// `int rho phi_a,i phi_b,j`), else written out.
fn kernel_name(names: &Names, density: &str, k: &Kernel, upper: &str, st: Style) -> String {
    let it = &k.integrand;
    if is_rigid_kernel(k) {
        // A rigid body's kernel (see the IR's "free speeds"): its weight.
        let w = notation::weight(names, &it.weight, "x", st);
        return if it.weight.terms.len() > 1 {
            format!("({w})")
        } else {
            w
        };
    }
    let is_density = it.weight.terms.len() == 1
        && it.weight.terms[0].x_power == 0
        && it.weight.terms[0].coeff.num == 1
        && it.weight.terms[0].coeff.den == 1
        && it.weight.terms[0].constants.len() == 1
        && it.weight.terms[0].constants[0].0 == density
        && it.weight.terms[0].constants[0].1 == 1;
    if matches!(k.domain, Domain::Integral)
        && is_density
        && it.nested.is_empty()
        && it.modes.len() == 2
        && it.modes.iter().all(|m| m.derivative == 0)
    {
        // Row (i) field first: M^{ab}_{ij} = int rho phi_a,i phi_b,j.
        let (mi, mj) = if it.modes[0].index == crate::ir::Index::I {
            (&it.modes[0], &it.modes[1])
        } else {
            (&it.modes[1], &it.modes[0])
        };
        let a = direction_name(names, &mi.field);
        let b = direction_name(names, &mj.field);
        return match st {
            Style::Latex => format!("M^{{{a}{b}}}_{{ij}}"),
            Style::Text => format!("M{a}{b}_ij"),
        };
    }
    notation::kernel(names, k, upper, st)
}

/// A kernel without modes at the point 0: a rigid body's term.
fn is_rigid_kernel(k: &Kernel) -> bool {
    matches!(&k.domain, Domain::Point { at } if at.terms.is_empty())
        && k.integrand.modes.is_empty()
        && k.integrand.nested.is_empty()
}

fn term_line(names: &Names, density: &str, upper: &str, t: &Term, st: Style) -> String {
    let m = notation::motion(names, &t.motion, st);
    let k = kernel_name(names, density, &t.kernel, upper, st);
    if is_rigid_kernel(&t.kernel) && k == "1" && t.coordinate.is_none() {
        // A rigid load: the input alone.
        return if t.motion.terms.len() > 1 {
            format!("({m})")
        } else {
            m
        };
    }
    let mot = if m == "1" {
        String::new()
    } else if m == "-1" {
        "-".to_string()
    } else if t.motion.terms.len() > 1 {
        format!("({m}) ")
    } else {
        format!("{m} ")
    };
    let sep = if st == Style::Latex { " \\, " } else { " * " };
    match &t.coordinate {
        Some(c) if t.products.is_empty() => {
            format!("{mot}{k}{sep}{}", notation::coordinate(names, c, st))
        }
        Some(_) => format!("{mot}{k}{sep}{}", notation::factors(names, t.factors(), st)),
        None => format!("{mot}{k}"),
    }
}

fn density_name(d: &Derivation) -> String {
    let e = &d.kinematics.density;
    match e.terms() {
        [m] if m.coeff == crate::sym::Q::ONE && m.atoms.len() == 1 => match &m.atoms[0] {
            (crate::sym::Atom::Const(c), 1) => d.kinematics.names.constants[*c as usize].clone(),
            _ => String::new(),
        },
        _ => String::new(),
    }
}

fn upper_text(d: &Derivation, st: Style) -> String {
    notation::weight(&d.kinematics.names, &d.system.domain_upper, "x", st)
}

fn family(out: &mut String, d: &Derivation, f: Format, eq: &EquationFamily) {
    let names = &d.kinematics.names;
    let st = style(f);
    let density = density_name(d);
    let upper = upper_text(d, st);
    let dir = names
        .fields
        .iter()
        .find(|m| m.name == eq.field)
        .and_then(|m| m.direction)
        .map_or(String::new(), |k| {
            format!(" (direction {})", names.basis[k as usize])
        });
    let free = names
        .free
        .iter()
        .find(|fm| names.signals[usize::from(fm.signal)] == eq.field);
    let title = match free {
        Some(fm) => format!(
            "Equation of the free speed `{}` (coordinate `{}`), one row",
            eq.field, fm.angle
        ),
        None => format!(
            "Equations of `{}`{dir}, i = 1..{}",
            eq.field,
            count_of(names, &eq.field)
        ),
    };
    heading(out, f, 3, &title);
    let kinds = [
        TermKind::Mass,
        TermKind::Gyroscopic,
        TermKind::Damping,
        TermKind::Stiffness,
        TermKind::StiffnessCorrection,
        TermKind::Forcing,
    ];
    // Within a kind, by degree: a linear model's terms are all of degree 0
    // or 1 and read as before; higher degrees get their own heading.
    let max_degree = eq.terms.iter().map(Term::degree).max().unwrap_or(0);
    for (kind, degree) in kinds
        .into_iter()
        .flat_map(|k| (0..=max_degree.max(1)).map(move |d| (k, d)))
    {
        let terms: Vec<&Term> = eq
            .terms
            .iter()
            .filter(|t| t.kind == kind && t.degree().max(1) == degree.max(1))
            .collect();
        if terms.is_empty() || degree == 0 {
            continue;
        }
        let side = if kind == TermKind::Forcing {
            " (right-hand side)"
        } else if degree > 1 {
            match degree {
                2 => " (degree 2)",
                3 => " (degree 3)",
                _ => " (degree > 3)",
            }
        } else {
            ""
        };
        match f {
            Format::Text => {
                let _ = writeln!(out, "  {}{side}:", kind.label());
            }
            Format::Markdown => {
                let _ = writeln!(out, "**{}**{side}:\n", kind.label());
            }
            _ => {
                let _ = writeln!(out, "\\textbf{{{}}}{side}:\n", kind.label());
            }
        }
        for t in terms {
            let line = term_line(names, &density, &upper, t, st);
            match f {
                Format::Text => {
                    let _ = writeln!(out, "    {line}");
                }
                _ => item(out, f, &math(f, &line)),
            }
        }
        out.push('\n');
    }
}

/// Per free speed, the terms of the field equations that carry it (its
/// value or rate) in their motion factor, by family and kind: the coupling
/// of the beam to the free rigid motion (the free speed's own equation,
/// above, couples back through its terms with coordinates).
fn coupling(out: &mut String, d: &Derivation, f: Format) {
    let names = &d.kinematics.names;
    let st = style(f);
    let density = density_name(d);
    let upper = upper_text(d, st);
    let nfields = d.system.fields.len();
    for fs in &d.system.free_speeds {
        let speed = &d.system.signals[usize::from(fs.signal)];
        heading(
            out,
            f,
            2,
            &format!("Coupling of the field equations with the free speed `{speed}`"),
        );
        let _ = writeln!(
            out,
            "Terms whose motion factor has `{speed}` or `d{speed}` (states, not signals of time).\n"
        );
        for eq in d.system.equations.iter().take(nfields) {
            let mentions = |t: &&Term| {
                t.motion
                    .terms
                    .iter()
                    .any(|m| m.factors.iter().any(|(s, _)| s.signal == fs.signal))
            };
            let terms: Vec<&Term> = eq.terms.iter().filter(mentions).collect();
            if terms.is_empty() {
                continue;
            }
            let mut kinds: Vec<TermKind> = terms.iter().map(|t| t.kind).collect();
            kinds.dedup();
            let _ = match f {
                Format::Text => writeln!(out, "  in the equations of `{}`:", eq.field),
                _ => writeln!(out, "In the equations of `{}`:\n", eq.field),
            };
            for kind in kinds {
                for t in terms.iter().filter(|t| t.kind == kind) {
                    let line = format!(
                        "{}: {}",
                        kind.label(),
                        term_line(names, &density, &upper, t, st)
                    );
                    match f {
                        Format::Text => {
                            let _ = writeln!(out, "    {line}");
                        }
                        _ => item(out, f, &math(f, &line)),
                    }
                }
            }
            out.push('\n');
        }
    }
}

fn count_of(names: &Names, field: &str) -> String {
    names
        .fields
        .iter()
        .find(|m| m.name == field)
        .map_or_else(|| "?".into(), |m| m.count.clone())
}

/// `what (first order)`, or `what (to degree K)` above order 1.
fn degree_label(what: &str, order: u8) -> String {
    if order <= 1 {
        format!("{what} (first order)")
    } else {
        format!("{what} (to degree {order})")
    }
}

/// Render the whole derivation.
#[must_use]
pub fn render(d: &Derivation, f: Format) -> String {
    if f == Format::Json {
        return serde_json::to_string_pretty(&d.system).unwrap_or_default() + "\n";
    }
    let names = &d.kinematics.names;
    let st = style(f);
    let k = &d.kinematics;
    let mut out = String::new();
    let title = names
        .title
        .as_deref()
        .map_or(String::new(), |t| format!(": {t}"));
    heading(&mut out, f, 1, &format!("Model `{}`{title}", names.model));
    let conv = "Sums over repeated mode indices (j, k) are implied; i is the equation index. \
                Equations read: mass + gyroscopic + damping + stiffness + stiffness correction = forcing.";
    let _ = writeln!(out, "{conv}\n");
    if k.order > 1 {
        let _ = writeln!(
            out,
            "Order {}: every term of total degree at most {} in the coordinates and their rates \
             is kept. A term of degree 2 or 3 multiplies its factors in order, the first with \
             index j, the next with k and l (highest time derivative first, so the kind names \
             the first factor); terms are grouped by kind, then degree.\n",
            k.order, k.order
        );
    }
    heading(&mut out, f, 2, "Kinematics");
    let vec = |v: &crate::sym::Vector| -> String {
        let comps: Vec<String> = (0..3)
            .filter(|&c| !v.0[c].is_zero())
            .map(|c| {
                let b = if st == Style::Latex {
                    format!("\\mathbf{{{}}}", names.basis[c])
                } else {
                    names.basis[c].clone()
                };
                format!("({}) {b}", notation::expr(names, &v.0[c], st))
            })
            .collect();
        if comps.is_empty() {
            "0".into()
        } else {
            comps.join(" + ")
        }
    };
    let lines = [
        (
            format!("displacement {}", names.displacement),
            vec(&k.displacement),
        ),
        (
            degree_label("velocity vP", k.order),
            vec(&k.velocity.truncate(u32::from(k.order))),
        ),
        (
            degree_label("acceleration aP", k.order),
            vec(&k.acceleration),
        ),
    ];
    for (label, v) in &lines {
        match f {
            Format::Text => {
                let _ = writeln!(out, "{label} =\n    {v}\n");
            }
            _ => item(&mut out, f, &format!("{label}: {}", math(f, v))),
        }
    }
    out.push('\n');
    heading(&mut out, f, 2, "Partial velocities");
    for (fi, pv) in k.partial_velocities.iter().enumerate() {
        let label = format!("dvP/dqdot of `{}`", names.fields[fi].name);
        match f {
            Format::Text => {
                let _ = writeln!(out, "{label} =\n    {}\n", vec(pv));
            }
            _ => item(&mut out, f, &format!("{label}: {}", math(f, &vec(pv)))),
        }
    }
    for (n, pv) in k.free_partial_velocities.iter().enumerate() {
        let speed = &names.signals[usize::from(names.free[n].signal)];
        let label = format!("dvP/d{speed} of the free speed `{speed}`");
        match f {
            Format::Text => {
                let _ = writeln!(out, "{label} =\n    {}\n", vec(pv));
            }
            _ => item(&mut out, f, &format!("{label}: {}", math(f, &vec(pv)))),
        }
    }
    out.push('\n');
    heading(&mut out, f, 2, "Equations of motion");
    for eq in &d.system.equations {
        family(&mut out, d, f, eq);
    }
    if !d.system.free_speeds.is_empty() {
        coupling(&mut out, d, f);
    }
    if !k.hand.is_empty() {
        heading(&mut out, f, 2, "Hand-stated items");
        for h in &k.hand {
            let mode = if h.mode == HandMode::Check {
                "checked"
            } else {
                "used as given"
            };
            if h.difference.is_zero() {
                item(
                    &mut out,
                    f,
                    &format!(
                        "{} ({mode}): agrees with the derivation term by term",
                        h.what
                    ),
                );
            } else {
                item(
                    &mut out,
                    f,
                    &format!("{} ({mode}): DIFFERS; derived minus stated =", h.what),
                );
                for c in 0..3 {
                    for m in h.difference.0[c].terms() {
                        let e = crate::sym::Expr::from_monomials(vec![m.clone()]);
                        let line = format!("{}: {}", names.basis[c], notation::expr(names, &e, st));
                        match f {
                            Format::Text => {
                                let _ = writeln!(out, "      {line}");
                            }
                            _ => item(&mut out, f, &format!("  {}", math(f, &line))),
                        }
                    }
                }
            }
        }
        out.push('\n');
    }
    out
}

/// Hand-stated items that differ from the derivation (for `check` items,
/// this is what a user's audit is looking for).
#[must_use]
pub fn hand_differences(d: &Derivation) -> Vec<String> {
    d.kinematics
        .hand
        .iter()
        .filter(|h| !h.difference.is_zero())
        .map(|h| h.what.clone())
        .collect()
}

/// A term with field names replaced by their directions, for comparing
/// models whose fields are named differently (`u1` in CL, `s` in HDV).
fn canonical_term(names: &Names, t: &Term) -> String {
    let mut t = t.clone();
    let map = |f: &mut String| {
        *f = direction_name(names, f);
    };
    fn walk(it: &mut crate::ir::Integrand, map: &dyn Fn(&mut String)) {
        for m in &mut it.modes {
            map(&mut m.field);
        }
        for n in &mut it.nested {
            walk(n, map);
        }
    }
    walk(&mut t.kernel.integrand, &map);
    if let Some(c) = &mut t.coordinate {
        map(&mut c.field);
    }
    for c in &mut t.products {
        map(&mut c.field);
    }
    serde_json::to_string(&t).unwrap_or_default()
}

/// Only the terms in which two derivations differ, per equation family
/// matched by direction: `diff(cl, hdv)` shows exactly HDV's stiffening.
#[must_use]
pub fn diff(a: &Derivation, b: &Derivation, f: Format) -> String {
    let st = style(f);
    let mut out = String::new();
    let (na, nb) = (&a.kinematics.names, &b.kinematics.names);
    heading(
        &mut out,
        f,
        1,
        &format!("Differences between `{}` and `{}`", na.model, nb.model),
    );
    let mut any = false;
    let mut json = Vec::new();
    for ea in &a.system.equations {
        let dir = direction_name(na, &ea.field);
        let Some(eb) = b
            .system
            .equations
            .iter()
            .find(|e| direction_name(nb, &e.field) == dir)
        else {
            continue;
        };
        let ka: Vec<String> = ea.terms.iter().map(|t| canonical_term(na, t)).collect();
        let kb: Vec<String> = eb.terms.iter().map(|t| canonical_term(nb, t)).collect();
        let only_a: Vec<&Term> = ea
            .terms
            .iter()
            .zip(&ka)
            .filter(|(_, k)| !kb.contains(k))
            .map(|(t, _)| t)
            .collect();
        let only_b: Vec<&Term> = eb
            .terms
            .iter()
            .zip(&kb)
            .filter(|(_, k)| !ka.contains(k))
            .map(|(t, _)| t)
            .collect();
        if only_a.is_empty() && only_b.is_empty() {
            continue;
        }
        any = true;
        if f == Format::Json {
            json.push(serde_json::json!({
                "direction": dir,
                "fields": [ea.field, eb.field],
                "only_in_first": only_a,
                "only_in_second": only_b,
            }));
            continue;
        }
        heading(
            &mut out,
            f,
            2,
            &format!(
                "Equations of `{}` / `{}` (direction {dir})",
                ea.field, eb.field
            ),
        );
        for (label, terms, names, d) in [(&na.model, &only_a, na, a), (&nb.model, &only_b, nb, b)] {
            if terms.is_empty() {
                continue;
            }
            let density = density_name(d);
            let upper = upper_text(d, st);
            let _ = writeln!(out, "Only in `{label}`:\n");
            for t in terms.iter() {
                let line = format!(
                    "[{}] {}",
                    t.kind.label(),
                    term_line(names, &density, &upper, t, st)
                );
                match f {
                    Format::Text => {
                        let _ = writeln!(out, "    {line}");
                    }
                    _ => item(&mut out, f, &math(f, &line)),
                }
            }
            out.push('\n');
        }
    }
    if f == Format::Json {
        return serde_json::to_string_pretty(&json).unwrap_or_default() + "\n";
    }
    if !any {
        let _ = writeln!(out, "The two models have identical equations.");
    }
    out
}
