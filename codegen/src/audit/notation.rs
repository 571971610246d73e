//! How symbols are written for people: plain text for terminals and LaTeX
//! for Markdown/LaTeX audits, in the seed paper's notation where one exists
//! (`M^{ab}_{ij}`, `K^{B2}_{ij}`, `\dot q`, `\omega_3`).

use crate::derive::Names;
use crate::ir::{CoordRef, Domain, Index, Integrand, Kernel, MotionPoly, Rational, WeightPoly};
use crate::sym::{Atom, Expr, Idx, Monomial, Q};

/// Plain text or LaTeX.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// ASCII for terminals.
    Text,
    /// LaTeX math.
    Latex,
}

fn sum_index(n: u32) -> String {
    const NAMES: [&str; 6] = ["j", "k", "l", "m", "n", "p"];
    NAMES
        .get(n as usize)
        .map_or_else(|| format!("j{n}"), |s| (*s).to_string())
}

fn idx(i: Idx) -> String {
    match i {
        Idx::I => "i".into(),
        Idx::Sum(n) => sum_index(n),
    }
}

/// The name of spatial variable `v` (`x`, then `s`, `t`, ...).
fn var_name(names: &Names, v: u8, style: Style) -> String {
    match (v, style) {
        (0, _) => names.var.clone(),
        (1, Style::Latex) => "\\sigma".into(),
        (2, Style::Latex) => "\\tau".into(),
        (1, Style::Text) => "s".into(),
        (k, _) => format!("s{k}"),
    }
}

/// A signal's name, with its time derivative marked (`dw3`, `\dot\omega_3`).
#[must_use]
pub fn signal(names: &Names, k: u8, d: u8, style: Style) -> String {
    let base = names
        .signals
        .get(k as usize)
        .cloned()
        .unwrap_or_else(|| format!("sig{k}"));
    match style {
        Style::Text => format!("{}{}", "d".repeat(d as usize), base),
        Style::Latex => {
            let tex = latex_name(&base);
            match d {
                0 => tex,
                1 => format!("\\dot{{{tex}}}"),
                2 => format!("\\ddot{{{tex}}}"),
                _ => format!("{tex}^{{({d})}}"),
            }
        }
    }
}

/// `w3` -> `\omega_{3}`, `EIzz` -> `EI_{zz}`, `rho` -> `\rho`, `m_tip` -> `m_{tip}`.
#[must_use]
pub fn latex_name(name: &str) -> String {
    let greek = [
        ("rho", "\\rho"),
        ("w", "\\omega"),
        ("omega", "\\omega"),
        ("sigma", "\\sigma"),
        ("mu", "\\mu"),
    ];
    if let Some((head, tail)) = name.split_once('_') {
        return format!("{}_{{{}}}", latex_name(head), tail.replace('_', "\\_"));
    }
    let digits = name.trim_start_matches(|c: char| !c.is_ascii_digit());
    let (head, num) = if !digits.is_empty() && digits.chars().all(|c| c.is_ascii_digit()) {
        (&name[..name.len() - digits.len()], digits)
    } else {
        (name, "")
    };
    let head_tex = greek
        .iter()
        .find(|(g, _)| *g == head)
        .map_or_else(|| head.to_string(), |(_, t)| (*t).to_string());
    let head_tex = if head == "EIzz" || head == "EIyy" {
        format!("EI_{{{}}}", &head[2..])
    } else {
        head_tex
    };
    if num.is_empty() {
        head_tex
    } else {
        format!("{head_tex}_{{{num}}}")
    }
}

fn field_short(names: &Names, f: &str) -> String {
    let _ = names;
    f.to_string()
}

fn primes(d: u8, style: Style) -> String {
    match (style, d) {
        (_, 0) => String::new(),
        (Style::Text, d) if d <= 3 => "'".repeat(d as usize),
        (Style::Latex, d) if d <= 3 => "\\prime".repeat(d as usize),
        (_, d) => format!("({d})"),
    }
}

fn mode(names: &Names, field: &str, index: &str, deriv: u8, at: &str, style: Style) -> String {
    match style {
        Style::Text => format!(
            "phi{}_{},{}({at})",
            primes(deriv, style),
            field_short(names, field),
            index
        ),
        Style::Latex => {
            let p = if deriv == 0 {
                String::new()
            } else {
                format!("^{{{}}}", primes(deriv, style))
            };
            format!("\\phi{p}_{{{},{}}}({at})", latex_name(field), index)
        }
    }
}

fn coord(names: &Names, field: &str, index: &str, order: u8, style: Style) -> String {
    let _ = names;
    match style {
        Style::Text => format!(
            "{}_{},{}",
            ["q", "qd", "qdd"]
                .get(order as usize)
                .copied()
                .unwrap_or("q?"),
            field,
            index
        ),
        Style::Latex => {
            let base = match order {
                0 => "q".to_string(),
                1 => "\\dot q".to_string(),
                2 => "\\ddot q".to_string(),
                k => format!("q^{{({k})}}"),
            };
            format!("{base}_{{{},{}}}", latex_name(field), index)
        }
    }
}

fn pow(base: String, p: u32, style: Style) -> String {
    if p == 1 {
        base
    } else if style == Style::Latex {
        format!("{base}^{{{p}}}")
    } else {
        format!("{base}^{p}")
    }
}

fn atom(names: &Names, a: &Atom, style: Style) -> String {
    match a {
        Atom::Const(c) => {
            let n = &names.constants[*c as usize];
            if style == Style::Latex {
                latex_name(n)
            } else {
                n.clone()
            }
        }
        Atom::Signal { k, d } => signal(names, *k, *d, style),
        Atom::Var(v) => var_name(names, *v, style),
        Atom::Mode {
            field,
            idx: i,
            deriv,
            var,
        } => mode(
            names,
            &names.fields[*field as usize].name,
            &idx(*i),
            *deriv,
            &var_name(names, *var, style),
            style,
        ),
        Atom::Coord {
            field,
            idx: i,
            order,
        } => coord(
            names,
            &names.fields[*field as usize].name,
            &idx(*i),
            *order,
            style,
        ),
        Atom::Int(int) => {
            let upper = var_name(names, int.var - 1, style);
            let v = var_name(names, int.var, style);
            let body = monomial_body(names, &int.body, style);
            match style {
                Style::Text => format!("int_0^{upper}[{body}] d{v}"),
                Style::Latex => format!("\\int_0^{{{upper}}} {body} \\, d{v}"),
            }
        }
    }
}

/// A monomial's factors, split into those with positive powers (numerator)
/// and those with negative powers (denominator, powers negated).
fn monomial_parts(names: &Names, m: &Monomial, style: Style) -> (Vec<String>, Vec<String>) {
    let mut num = Vec::new();
    let mut den = Vec::new();
    for (a, p) in &m.atoms {
        let base = atom(names, a, style);
        if *p < 0 {
            den.push(pow(base, p.unsigned_abs(), style));
        } else {
            num.push(pow(base, p.unsigned_abs(), style));
        }
    }
    (num, den)
}

fn monomial_body(names: &Names, m: &Monomial, style: Style) -> String {
    let (num, den) = monomial_parts(names, m, style);
    if den.is_empty() {
        if num.is_empty() {
            "1".into()
        } else {
            num.join(" ")
        }
    } else {
        signed_term(Q::ONE, true, &num, &den, style)
    }
}

/// One signed term of a sum: coefficient `q` times the product of `num`
/// divided by the product of `den` (`first`: no leading ` + `). Without a
/// denominator this is the coefficient prefix followed by the factors; with
/// one it is a fraction, `\frac{x}{2 L}` in LaTeX and `x/(2 L)` in text.
fn signed_term(q: Q, first: bool, num: &[String], den: &[String], style: Style) -> String {
    if den.is_empty() {
        return format!(
            "{}{}",
            coeff_prefix(q, first, !num.is_empty(), style),
            num.join(" ")
        );
    }
    let sign = coeff_prefix(
        if q.is_negative() { -Q::ONE } else { Q::ONE },
        first,
        true,
        style,
    );
    let a = q.abs();
    let mut top = Vec::new();
    if a.num() != 1 || num.is_empty() {
        top.push(a.num().to_string());
    }
    top.extend(num.iter().cloned());
    let mut bottom = Vec::new();
    if a.den() != 1 {
        bottom.push(a.den().to_string());
    }
    bottom.extend(den.iter().cloned());
    let (top, bottom_parts) = (top.join(" "), bottom.len());
    let bottom = bottom.join(" ");
    match style {
        Style::Latex => format!("{sign}\\frac{{{top}}}{{{bottom}}}"),
        Style::Text if bottom_parts > 1 => format!("{sign}{top}/({bottom})"),
        Style::Text => format!("{sign}{top}/{bottom}"),
    }
}

fn coeff_prefix(q: Q, first: bool, has_rest: bool, style: Style) -> String {
    let sign = if q.is_negative() {
        if first {
            "-".to_string()
        } else {
            " - ".to_string()
        }
    } else if first {
        String::new()
    } else {
        " + ".to_string()
    };
    let a = q.abs();
    let mag = if a == Q::ONE && has_rest {
        String::new()
    } else if a.den() == 1 {
        format!("{}{}", a.num(), if has_rest { " " } else { "" })
    } else if style == Style::Latex {
        format!(
            "\\frac{{{}}}{{{}}}{}",
            a.num(),
            a.den(),
            if has_rest { " " } else { "" }
        )
    } else {
        format!("{}/{}{}", a.num(), a.den(), if has_rest { " " } else { "" })
    };
    format!("{sign}{mag}")
}

/// A symbolic expression (summation over repeated indices implied).
#[must_use]
pub fn expr(names: &Names, e: &Expr, style: Style) -> String {
    if e.is_zero() {
        return "0".into();
    }
    let mut s = String::new();
    for (k, m) in e.terms().iter().enumerate() {
        let (num, den) = monomial_parts(names, m, style);
        s.push_str(&signed_term(m.coeff, k == 0, &num, &den, style));
    }
    s
}

fn rational(r: Rational) -> Q {
    Q::new(i128::from(r.num), i128::from(r.den))
}

/// A motion polynomial, e.g. `w2^2 + w3^2`, `2 w2`, `-dv1`.
#[must_use]
pub fn motion(names: &Names, m: &MotionPoly, style: Style) -> String {
    let mut s = String::new();
    for (k, t) in m.terms.iter().enumerate() {
        let parts: Vec<String> = t
            .factors
            .iter()
            .map(|(sig, p)| pow(signal(names, sig.signal, sig.derivative, style), *p, style))
            .collect();
        s.push_str(&coeff_prefix(
            rational(t.coeff),
            k == 0,
            !parts.is_empty(),
            style,
        ));
        s.push_str(&parts.join(" "));
    }
    s
}

/// A weight polynomial in `x` and constants.
#[must_use]
pub fn weight(names: &Names, w: &WeightPoly, var: &str, style: Style) -> String {
    let mut s = String::new();
    for (k, t) in w.terms.iter().enumerate() {
        let mut num = Vec::new();
        let mut den = Vec::new();
        for (c, p) in &t.constants {
            let name = if style == Style::Latex {
                latex_name(c)
            } else {
                c.clone()
            };
            let factor = pow(name, p.unsigned_abs(), style);
            if *p < 0 {
                den.push(factor);
            } else {
                num.push(factor);
            }
        }
        if t.x_power > 0 {
            num.push(pow(var.to_string(), t.x_power, style));
        }
        s.push_str(&signed_term(rational(t.coeff), k == 0, &num, &den, style));
    }
    let _ = names;
    if s.is_empty() { "0".into() } else { s }
}

fn index_name(i: Index) -> &'static str {
    i.name()
}

fn integrand(names: &Names, it: &Integrand, depth: u8, style: Style) -> String {
    let v = var_name(names, depth, style);
    let mut parts = Vec::new();
    let w = weight(names, &it.weight, &v, style);
    if w != "1" {
        if it.weight.terms.len() > 1 {
            parts.push(format!("({w})"));
        } else {
            parts.push(w);
        }
    }
    for m in &it.modes {
        parts.push(mode(
            names,
            &m.field,
            index_name(m.index),
            m.derivative,
            &v,
            style,
        ));
    }
    for n in &it.nested {
        let inner_v = var_name(names, depth + 1, style);
        let body = integrand(names, n, depth + 1, style);
        parts.push(match style {
            Style::Text => format!("int_0^{v}[{body}] d{inner_v}"),
            Style::Latex => format!("\\left[\\int_0^{{{v}}} {body} \\, d{inner_v}\\right]"),
        });
    }
    if parts.is_empty() {
        "1".into()
    } else {
        parts.join(" ")
    }
}

/// A kernel, written out: `int_0^L rho phi_u2,i(x) phi_u2,j(x) dx`.
#[must_use]
pub fn kernel(names: &Names, k: &Kernel, upper: &str, style: Style) -> String {
    let body = integrand(names, &k.integrand, 0, style);
    let x = var_name(names, 0, style);
    match (&k.domain, style) {
        (Domain::Integral, Style::Text) => format!("int_0^{upper} {body} d{x}"),
        (Domain::Integral, Style::Latex) => format!("\\int_0^{{{upper}}} {body} \\, d{x}"),
        (Domain::Point { at }, _) => {
            let at = weight(names, at, &x, style);
            match style {
                Style::Text => format!("[{body}]_({x}={at})"),
                Style::Latex => format!("\\left.{body}\\right|_{{{x}={at}}}"),
            }
        }
    }
}

/// The coordinate a term multiplies, with the column index.
#[must_use]
pub fn coordinate(names: &Names, c: &CoordRef, style: Style) -> String {
    coord(names, &c.field, "j", c.order, style)
}
