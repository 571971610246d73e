//! The `derive` phase: from a checked description to Kane's generalized
//! forces, symbolically.
//!
//! 1. Lower the description's expressions to symbolic scalars and vectors
//!    ([`crate::sym`]): fields become mode sums `phi_{f,n}(x) q_{f,n}`.
//! 2. Compose the velocity of the generic point (given, or
//!    `vO + w x (r + u) + dA(u)/dt`), its partial velocities with respect to
//!    each field's generalized speeds, and its acceleration `dN(vP)/dt`.
//! 3. Form, per field `a`, the integrands of Kane's equation
//!    `int rho (dvP/dqdot_{a,i}) . aP dx + sum_points m (dvP/dqdot_{a,i}) . aP
//!    + int dU'/dq_{a,i} dx + int dR'/dqdot_{a,i} dx = 0` (`U'` the strain
//!    energy density, `R'` the Rayleigh dissipation density: the generalized
//!    active force of the dissipation is `F_r = -dR/dqdot_r`).
//!
//! Nothing here knows the seed paper's beam: every model-specific fact comes
//! from the description. Collection into the term table is `linearize`'s job.

use crate::ast::{self, BinOp, Expr as AstExpr, HandMode, HandTarget, Velocity};
use crate::sym::{Atom, Expr, Idx, Q, Vector};
use proc_macro2::Span;
use std::collections::HashMap;

/// A problem found while lowering a description that the checker let pass
/// (the checker catches most; this is the backstop that keeps `derive` from
/// panicking on anything).
#[derive(Clone, Debug)]
pub struct DeriveError {
    /// What is wrong.
    pub message: String,
    /// Where.
    pub span: Span,
}

fn err<T>(span: Span, message: impl Into<String>) -> Result<T, DeriveError> {
    Err(DeriveError {
        message: message.into(),
        span,
    })
}

/// A lowered value.
#[derive(Clone, Debug)]
pub enum Value {
    /// A scalar expression.
    Scalar(Expr),
    /// A vector in the frame basis.
    Vector(Vector),
}

/// The names behind the symbolic engine's numeric ids.
#[derive(Clone, Debug, Default)]
pub struct Names {
    /// Model name.
    pub model: String,
    /// Optional title.
    pub title: Option<String>,
    /// Constants, by id.
    pub constants: Vec<String>,
    /// The six signals `w1 w2 w3 v1 v2 v3` (as named in the description).
    pub signals: Vec<String>,
    /// Basis vector names.
    pub basis: Vec<String>,
    /// The spatial variable's name.
    pub var: String,
    /// Fields, by id.
    pub fields: Vec<FieldMeta>,
    /// Name of the displacement vector.
    pub displacement: String,
    /// The free rigid speeds, in declaration order (see
    /// [`kanegen_runtime::ir::FreeSpeed`]).
    pub free: Vec<FreeMeta>,
    /// The applied loads' input signals (indices into `signals`, after the
    /// frame's six): torques, then forces, each in declaration order.
    pub inputs: Vec<u8>,
}

/// A free rigid speed.
#[derive(Clone, Debug)]
pub struct FreeMeta {
    /// The speed's signal (index into [`Names::signals`]).
    pub signal: u8,
    /// Its generalized coordinate's name (`theta3`).
    pub angle: String,
}

/// A field that carries coordinates.
#[derive(Clone, Debug)]
pub struct FieldMeta {
    /// Field name.
    pub name: String,
    /// Mode family.
    pub family: String,
    /// Mode-count parameter name (or the literal count).
    pub count: String,
    /// Direction in the basis, if the displacement's linear part uses the
    /// field in exactly one component.
    pub direction: Option<u8>,
}

/// Where an integrand lives.
#[derive(Clone, Debug, PartialEq)]
pub enum Site {
    /// Over the body's domain.
    Body,
    /// A rigid body's term: no spatial dependence, no modes (a kernel that
    /// is its weight of constants).
    Rigid,
    /// At a point mass located at the given expression of constants.
    Point(Expr),
}

/// One part of a field's Kane equation: `int integrand` over the body, or the
/// integrand evaluated at a point.
#[derive(Clone, Debug)]
pub struct Contribution {
    /// Where.
    pub site: Site,
    /// What it is, for the audit: "inertia", "point inertia", "elastic",
    /// "dissipation".
    pub source: &'static str,
    /// The integrand (already multiplied by density or point mass).
    pub integrand: Expr,
}

/// A hand-stated item compared with the derivation.
#[derive(Clone, Debug)]
pub struct HandComparison {
    /// What was stated (`partial velocity of u2`, `acceleration`).
    pub what: String,
    /// `check` or `use`.
    pub mode: HandMode,
    /// Derived minus stated, per component (zero when they agree).
    pub difference: Vector,
    /// The stated value.
    pub stated: Vector,
    /// The derived value.
    pub derived: Vector,
}

/// Everything the derivation produced, before collection into terms.
#[derive(Clone, Debug)]
pub struct Kinematics {
    /// The highest total degree in the coordinates kept in the equations
    /// (1: linearized).
    pub order: u8,
    /// Names of ids.
    pub names: Names,
    /// Upper end of the domain (an expression of constants).
    pub upper: Expr,
    /// Mass per unit length.
    pub density: Expr,
    /// Elastic displacement, to degree `order + 1`.
    pub displacement: Vector,
    /// Velocity of the generic point, to degree `order + 1`.
    pub velocity: Vector,
    /// Partial velocities per field (to degree `order`: what the equations
    /// use).
    pub partial_velocities: Vec<Vector>,
    /// Acceleration of the generic point (to degree `order`).
    pub acceleration: Vector,
    /// Strain energy density (to degree `order + 1`).
    pub strain_energy: Expr,
    /// Rayleigh dissipation density (a quadratic form in the rates; zero
    /// without a `dissipation` item).
    pub dissipation: Expr,
    /// Per field, the parts of its Kane equation.
    pub equations: Vec<Vec<Contribution>>,
    /// Per free speed ([`Names::free`]), the beam point's partial velocity
    /// `d vP / d w` (to degree `order`).
    pub free_partial_velocities: Vec<Vector>,
    /// Per free speed, the parts of its Kane equation (one row).
    pub free_equations: Vec<Vec<Contribution>>,
    /// Hand-stated items and how they compare.
    pub hand: Vec<HandComparison>,
}

struct Lowerer<'a> {
    env: HashMap<String, Value>,
    fields: HashMap<String, u16>,
    model: &'a ast::Model,
}

impl Lowerer<'_> {
    fn lower(&self, e: &AstExpr) -> Result<Value, DeriveError> {
        match e {
            AstExpr::Number { num, den, span } => {
                if *den == 0 {
                    return err(*span, "division by zero in a number literal");
                }
                Ok(Value::Scalar(Expr::num(Q::new(
                    i128::from(*num),
                    i128::from(*den),
                ))))
            }
            AstExpr::Ident(n) => {
                if let Some(&f) = self.fields.get(&n.text) {
                    return Ok(Value::Scalar(field_sum(f)));
                }
                match self.env.get(&n.text) {
                    Some(v) => Ok(v.clone()),
                    None => err(n.span, format!("unknown symbol `{}`", n.text)),
                }
            }
            AstExpr::Neg { expr, .. } => Ok(match self.lower(expr)? {
                Value::Scalar(s) => Value::Scalar(s.neg()),
                Value::Vector(v) => Value::Vector(v.neg()),
            }),
            AstExpr::Binary { op, lhs, rhs, span } => {
                let span = *span;
                if *op == BinOp::Pow {
                    let base = self.scalar(lhs)?;
                    let n = match &**rhs {
                        AstExpr::Number { num, den: 1, .. } if *num >= 0 && *num <= 16 => {
                            *num as u32
                        }
                        other => {
                            return err(
                                other.span(),
                                "expected a small non-negative integer exponent (0..=16)",
                            );
                        }
                    };
                    return Ok(Value::Scalar(base.pow(n)));
                }
                let a = self.lower(lhs)?;
                let b = self.lower(rhs)?;
                match (op, a, b) {
                    (BinOp::Add, Value::Scalar(a), Value::Scalar(b)) => {
                        Ok(Value::Scalar(a.add(&b)))
                    }
                    (BinOp::Sub, Value::Scalar(a), Value::Scalar(b)) => {
                        Ok(Value::Scalar(a.sub(&b)))
                    }
                    (BinOp::Add, Value::Vector(a), Value::Vector(b)) => {
                        Ok(Value::Vector(a.add(&b)))
                    }
                    (BinOp::Sub, Value::Vector(a), Value::Vector(b)) => {
                        Ok(Value::Vector(a.sub(&b)))
                    }
                    (BinOp::Mul, Value::Scalar(a), Value::Scalar(b)) => {
                        Ok(Value::Scalar(a.mul(&b)))
                    }
                    (BinOp::Mul, Value::Scalar(a), Value::Vector(b))
                    | (BinOp::Mul, Value::Vector(b), Value::Scalar(a)) => {
                        Ok(Value::Vector(b.scale(&a)))
                    }
                    (BinOp::Div, num, Value::Scalar(b)) => {
                        if b.is_zero() {
                            return err(rhs.span(), "division by zero");
                        }
                        // Quotients of constants live in the coefficient
                        // domain: `x / (2 L)` is `1/2 x L^-1`.
                        let Some(inv) = b.recip_constant() else {
                            return err(
                                rhs.span(),
                                format!(
                                    "expected a product of constants and numbers to divide by, \
                                     found {}",
                                    divisor_kind(&b)
                                ),
                            );
                        };
                        Ok(match num {
                            Value::Scalar(a) => Value::Scalar(a.mul(&inv)),
                            Value::Vector(a) => Value::Vector(a.scale(&inv)),
                        })
                    }
                    _ => err(span, "operands have mismatched types (scalar and vector)"),
                }
            }
            AstExpr::Call { func, args, span } => self.call(func, args, *span),
        }
    }

    fn scalar(&self, e: &AstExpr) -> Result<Expr, DeriveError> {
        match self.lower(e)? {
            Value::Scalar(s) => Ok(s),
            Value::Vector(_) => err(e.span(), "expected a scalar, found a vector"),
        }
    }

    fn vector(&self, e: &AstExpr) -> Result<Vector, DeriveError> {
        match self.lower(e)? {
            Value::Vector(v) => Ok(v),
            Value::Scalar(_) => err(e.span(), "expected a vector, found a scalar"),
        }
    }

    fn call(&self, func: &ast::Name, args: &[AstExpr], span: Span) -> Result<Value, DeriveError> {
        let arity = |n: &[usize]| -> Result<(), DeriveError> {
            if n.contains(&args.len()) {
                Ok(())
            } else {
                err(
                    span,
                    format!(
                        "`{}` takes {:?} arguments, found {}",
                        func.text,
                        n,
                        args.len()
                    ),
                )
            }
        };
        match func.text.as_str() {
            "int" => {
                arity(&[3])?;
                match &args[0] {
                    AstExpr::Number { num: 0, .. } => {}
                    other => return err(other.span(), "expected the lower limit `0`"),
                }
                match &args[1] {
                    AstExpr::Ident(n) if n.text == self.model.body.var.text => {}
                    other => {
                        return err(
                            other.span(),
                            format!(
                                "expected the upper limit `{}` (the spatial variable)",
                                self.model.body.var.text
                            ),
                        );
                    }
                }
                let f = self.scalar(&args[2])?;
                Ok(Value::Scalar(f.shift_vars(0, 1).integrate_from_zero(1)))
            }
            "d" => {
                arity(&[2, 3])?;
                match &args[1] {
                    AstExpr::Ident(n) if n.text == self.model.body.var.text => {}
                    other => return err(other.span(), "expected the spatial variable"),
                }
                let n = match args.get(2) {
                    None => 1,
                    Some(AstExpr::Number { num, den: 1, .. }) if (1..=8).contains(num) => {
                        *num as u32
                    }
                    Some(other) => return err(other.span(), "expected a derivative order 1..=8"),
                };
                Ok(match self.lower(&args[0])? {
                    Value::Scalar(mut s) => {
                        for _ in 0..n {
                            s = s.d_var(0);
                        }
                        Value::Scalar(s)
                    }
                    Value::Vector(mut v) => {
                        for _ in 0..n {
                            v = v.d_var(0);
                        }
                        Value::Vector(v)
                    }
                })
            }
            "dt_A" => {
                arity(&[1])?;
                Ok(match self.lower(&args[0])? {
                    Value::Scalar(s) => Value::Scalar(s.d_time()),
                    Value::Vector(v) => Value::Vector(v.d_time_a()),
                })
            }
            "dt_N" => {
                arity(&[1])?;
                let v = self.vector(&args[0])?;
                Ok(Value::Vector(v.d_time_n(&self.omega())))
            }
            "cross" => {
                arity(&[2])?;
                Ok(Value::Vector(
                    self.vector(&args[0])?.cross(&self.vector(&args[1])?),
                ))
            }
            "dot" => {
                arity(&[2])?;
                Ok(Value::Scalar(
                    self.vector(&args[0])?.dot(&self.vector(&args[1])?),
                ))
            }
            "phi" => {
                arity(&[2])?;
                let f = match &args[0] {
                    AstExpr::Ident(n) => match self.fields.get(&n.text) {
                        Some(&f) => f,
                        None => {
                            return err(n.span, format!("`{}` is not an expanded field", n.text));
                        }
                    },
                    other => return err(other.span(), "expected a field name"),
                };
                match &args[1] {
                    AstExpr::Ident(n) if n.text == "i" => {}
                    other => return err(other.span(), "expected the equation index `i`"),
                }
                Ok(Value::Scalar(Expr::atom(Atom::Mode {
                    field: f,
                    idx: Idx::I,
                    deriv: 0,
                    var: 0,
                })))
            }
            other => err(
                func.span,
                format!("unknown or unsupported function `{other}`"),
            ),
        }
    }

    fn omega(&self) -> Vector {
        match self.env.get(&self.model.frame.angular_velocity.text) {
            Some(Value::Vector(v)) => v.clone(),
            _ => Vector::zero(),
        }
    }
}

/// What a divisor that is not a product of constants is, for messages.
fn divisor_kind(b: &Expr) -> &'static str {
    let atoms = || {
        b.terms()
            .iter()
            .flat_map(|m| m.atoms.iter().map(|(a, _)| a))
    };
    if atoms().any(|a| matches!(a, Atom::Coord { .. } | Atom::Mode { .. })) {
        "an expression of a field"
    } else if atoms().any(|a| matches!(a, Atom::Signal { .. })) {
        "an expression of a motion signal"
    } else if atoms().any(|a| matches!(a, Atom::Var(_) | Atom::Int(_))) {
        "an expression of the spatial variable"
    } else {
        "a sum"
    }
}

/// Checks that `r` (the dissipation, truncated to second order in the
/// coordinates and rates, all that the linearized equations see) is
/// Rayleigh's form `1/2 qdot^T C qdot`: every monomial is the product of
/// exactly two rates (coordinates differentiated once in time) and of
/// constants, the spatial variable and mode functions; no coordinate, no
/// acceleration, no motion signal (a motion-dependent dissipation would not
/// be a constant damping matrix).
fn rayleigh_form(r: &Expr) -> Result<Expr, String> {
    if r.is_zero() {
        return Err("the dissipation is zero to second order in the rates: \
                    it must be a quadratic form in the rates, e.g. \
                    `1/2 * eta * EIzz * d(dt_A(u2), x, 2)^2`"
            .into());
    }
    for m in r.terms() {
        let mut rates = 0;
        for (a, p) in &m.atoms {
            match a {
                Atom::Coord { order: 1, .. } => rates += p.unsigned_abs(),
                Atom::Coord { order, .. } => {
                    return Err(format!(
                        "the dissipation must be a quadratic form in the rates only \
                         (Rayleigh's `1/2 qdot^T C qdot`), but a term has a {} of a field",
                        if *order == 0 {
                            "coordinate (not a rate)"
                        } else {
                            "second time derivative"
                        }
                    ));
                }
                Atom::Signal { .. } => {
                    return Err("the dissipation must be a quadratic form in the rates \
                                with constant coefficients, but a term depends on a \
                                motion signal"
                        .into());
                }
                _ => {}
            }
        }
        if rates != 2 {
            return Err(format!(
                "the dissipation must be quadratic in the rates (Rayleigh's \
                 `1/2 qdot^T C qdot`), but a term is of degree {rates} in them"
            ));
        }
    }
    Ok(r.clone())
}

/// `sum_n phi_{f,n}(x) q_{f,n}`.
fn field_sum(f: u16) -> Expr {
    // One monomial: the mode and the coordinate share the summation index.
    Expr::from_monomials(vec![crate::sym::Monomial {
        coeff: Q::ONE,
        atoms: vec![
            (
                Atom::Mode {
                    field: f,
                    idx: Idx::Sum(0),
                    deriv: 0,
                    var: 0,
                },
                1,
            ),
            (
                Atom::Coord {
                    field: f,
                    idx: Idx::Sum(0),
                    order: 0,
                },
                1,
            ),
        ],
    }])
}

fn overflow_error(span: Span) -> DeriveError {
    DeriveError {
        message: "a coefficient of the derivation is too large for exact rational arithmetic \
                  (128-bit): rescale the constants or literals of this body"
            .into(),
        span,
    }
}

/// The orders a derivation supports (see [`derive_order`]).
pub const SUPPORTED_ORDERS: [u8; 3] = [1, 2, 3];

/// Lower and derive a checked model to first order (the linearized
/// equations).
///
/// # Errors
/// Returns every lowering problem found (the checker normally reports them
/// first, with better messages).
pub fn derive(model: &ast::Model) -> Result<Kinematics, Vec<DeriveError>> {
    derive_order(model, 1)
}

/// Lower and derive a checked model, keeping every term of Kane's equations
/// of total degree at most `order` in the coordinates and their rates.
///
/// Why each truncation is exact to degree `K = order`: Kane's equation `i` is
/// `int rho v_i . a + dU/dq_i`. The partial velocity `v_i = du/dq_i` (plus
/// the rigid part) loses one degree of the displacement, and it multiplies
/// the acceleration, whose degree-0 part (the prescribed motion) is not
/// small; so `v_i` is needed to degree `K`, hence the displacement to degree
/// `K + 1`. The acceleration multiplies the degree-0 mode shape of `v_i`, so
/// it is needed to degree `K`. `dU/dq_i` to degree `K` needs `U` to degree
/// `K + 1`. Every product is therefore truncated at `K + 1` while lowering
/// (exact, since degrees only add), and the partial velocities, the
/// acceleration and every integrand at `K`.
///
/// # Errors
/// An order outside [`SUPPORTED_ORDERS`], or every lowering problem found.
pub fn derive_order(model: &ast::Model, order: u8) -> Result<Kinematics, Vec<DeriveError>> {
    if !SUPPORTED_ORDERS.contains(&order) {
        return Err(vec![DeriveError {
            message: unsupported_order_message(i64::from(order)),
            span: model.name.span,
        }]);
    }
    crate::sym::with_max_order(u32::from(order) + 1, || derive_at(model, order))
}

/// The message for an order the derivation does not support.
#[must_use]
pub fn unsupported_order_message(order: i64) -> String {
    let list: Vec<String> = SUPPORTED_ORDERS.iter().map(u8::to_string).collect();
    format!(
        "unsupported order {order}: the supported orders are {}",
        list.join(", ")
    )
}

fn derive_at(model: &ast::Model, order: u8) -> Result<Kinematics, Vec<DeriveError>> {
    let k = u32::from(order);
    let mut errors = Vec::new();
    let mut names = Names {
        model: model.name.text.clone(),
        title: model.title.clone(),
        var: model.body.var.text.clone(),
        ..Names::default()
    };
    let mut env: HashMap<String, Value> = HashMap::new();
    for (k, c) in model.constants.iter().enumerate() {
        names.constants.push(c.text.clone());
        env.insert(
            c.text.clone(),
            Value::Scalar(Expr::atom(Atom::Const(k as u16))),
        );
    }
    let f = &model.frame;
    let mut w = Vector::zero();
    let mut v = Vector::zero();
    for k in 0..3 {
        names.signals.push(f.w_components[k].text.clone());
        w.0[k] = Expr::atom(Atom::Signal { k: k as u8, d: 0 });
        env.insert(
            f.w_components[k].text.clone(),
            Value::Scalar(w.0[k].clone()),
        );
    }
    for k in 0..3 {
        names.signals.push(f.v_components[k].text.clone());
        v.0[k] = Expr::atom(Atom::Signal {
            k: 3 + k as u8,
            d: 0,
        });
        env.insert(
            f.v_components[k].text.clone(),
            Value::Scalar(v.0[k].clone()),
        );
    }
    for k in 0..3 {
        names.basis.push(f.basis[k].text.clone());
        env.insert(f.basis[k].text.clone(), Value::Vector(Vector::basis(k)));
    }
    // Inputs of the applied loads: signals after the frame's six.
    for name in model
        .torques
        .iter()
        .map(|t| &t.input)
        .chain(model.body.forces.iter().map(|f| &f.input))
    {
        names.inputs.push(names.signals.len() as u8);
        names.signals.push(name.text.clone());
    }
    for fr in &f.free {
        match names.signals[..6].iter().position(|s| *s == fr.speed.text) {
            Some(k) => names.free.push(FreeMeta {
                signal: k as u8,
                angle: fr.coordinate.text.clone(),
            }),
            None => errors.push(DeriveError {
                message: format!(
                    "`{}` is not a component of the frame's velocities",
                    fr.speed.text
                ),
                span: fr.speed.span,
            }),
        }
    }
    env.insert(f.angular_velocity.text.clone(), Value::Vector(w.clone()));
    env.insert(f.base_velocity.text.clone(), Value::Vector(v.clone()));
    env.insert(
        model.body.var.text.clone(),
        Value::Scalar(Expr::atom(Atom::Var(0))),
    );

    let mut fields = HashMap::new();
    for (k, fd) in model.body.fields.iter().enumerate() {
        fields.insert(fd.name.text.clone(), k as u16);
        names.fields.push(FieldMeta {
            name: fd.name.text.clone(),
            family: fd.family.text.clone(),
            count: crate::ast_count_text(fd),
            direction: None,
        });
    }
    let mut lw = Lowerer { env, fields, model };

    // Exact coefficients that overflow are reported at the item whose
    // lowering overflowed (see `sym::take_overflow`).
    let _ = crate::sym::take_overflow();
    macro_rules! try_or_push {
        ($e:expr, $default:expr) => {
            try_or_push!($e, $default, model.body.name.span)
        };
        ($e:expr, $default:expr, $span:expr) => {
            match $e {
                Ok(v) => {
                    if crate::sym::take_overflow() {
                        errors.push(overflow_error($span));
                        $default
                    } else {
                        v
                    }
                }
                Err(e) => {
                    errors.push(e);
                    $default
                }
            }
        };
    }

    for l in &model.body.lets {
        let value = try_or_push!(
            lw.lower(&l.value),
            Value::Scalar(Expr::zero()),
            l.value.span()
        );
        lw.env.insert(l.name.text.clone(), value);
    }
    let upper = try_or_push!(
        lw.scalar(&model.body.upper),
        Expr::zero(),
        model.body.upper.span()
    );
    let density = match &model.body.density {
        Some(d) => try_or_push!(lw.scalar(d), Expr::one(), (d).span()),
        None => Expr::one(),
    };
    let (u, u_name) = match &model.body.displacement {
        Some(d) => {
            let u = try_or_push!(lw.vector(&d.value), Vector::zero(), d.value.span());
            lw.env.insert(d.name.text.clone(), Value::Vector(u.clone()));
            (u, d.name.text.clone())
        }
        None => (Vector::zero(), "u".to_string()),
    };
    names.displacement = u_name;
    let r = match &model.body.position {
        Some(p) => {
            let r = try_or_push!(lw.vector(&p.value), Vector::zero(), p.value.span());
            lw.env.insert(p.name.text.clone(), Value::Vector(r.clone()));
            r
        }
        None => Vector::zero(),
    };
    // Directions: the component of u whose linear part carries the field.
    for (k, meta) in names.fields.iter_mut().enumerate() {
        let comps: Vec<u8> = (0..3u8)
            .filter(|&c| {
                u.0[c as usize].order_part(1).terms().iter().any(|m| {
                    m.atoms
                        .iter()
                        .any(|(a, _)| matches!(a, Atom::Coord { field, .. } if *field == k as u16))
                })
            })
            .collect();
        if comps.len() == 1 {
            meta.direction = Some(comps[0]);
        }
    }

    let velocity = match &model.body.velocity {
        Some(Velocity::Given(e)) => try_or_push!(lw.vector(e), Vector::zero(), (e).span()),
        Some(Velocity::Auto(_)) | None => v.add(&w.cross(&r.add(&u))).add(&u.d_time_a()),
    };
    let strain_energy = match &model.body.strain_energy {
        Some(e) => try_or_push!(lw.scalar(e), Expr::zero(), (e).span()),
        None => Expr::zero(),
    };
    let dissipation = match &model.body.dissipation {
        Some(e) => {
            let r = try_or_push!(lw.scalar(e), Expr::zero(), (e).span());
            match rayleigh_form(&r.truncate(2)) {
                Ok(r) => r,
                Err(message) => {
                    errors.push(DeriveError {
                        message,
                        span: crate::parse::full_span(e),
                    });
                    Expr::zero()
                }
            }
        }
        None => Expr::zero(),
    };
    let mut point_masses = Vec::new();
    for pm in &model.body.point_masses {
        let m = try_or_push!(lw.scalar(&pm.mass), Expr::zero(), pm.mass.span());
        let at = try_or_push!(lw.scalar(&pm.at), Expr::zero(), pm.at.span());
        point_masses.push((m, at));
    }

    let nf = names.fields.len();
    let mut partial_velocities: Vec<Vector> = (0..nf)
        .map(|f| velocity.d_coord(f as u16, 1).truncate(k))
        .collect();
    let mut acceleration = velocity.d_time_n(&w).truncate(k);

    let mut hand = Vec::new();
    for h in &model.body.hand_stated {
        let stated = try_or_push!(lw.vector(&h.value), Vector::zero(), h.value.span());
        let stated = stated.truncate(k);
        let (what, slot): (String, &mut Vector) = match &h.target {
            HandTarget::PartialVelocity(n) => match lw.fields.get(&n.text) {
                Some(&f) => (
                    format!("partial velocity of `{}`", n.text),
                    &mut partial_velocities[f as usize],
                ),
                None => {
                    errors.push(DeriveError {
                        message: format!("`{}` is not an expanded field", n.text),
                        span: n.span,
                    });
                    continue;
                }
            },
            HandTarget::Acceleration(_) => ("acceleration".to_string(), &mut acceleration),
        };
        let derived = slot.clone();
        let difference = derived.sub(&stated);
        if h.mode == HandMode::Use {
            *slot = stated.clone();
        }
        hand.push(HandComparison {
            what,
            mode: h.mode,
            difference,
            stated,
            derived,
        });
    }

    // Applied forces on the body: (input signal, position, direction).
    let mut forces = Vec::new();
    for (n, fo) in model.body.forces.iter().enumerate() {
        let signal = names.inputs[model.torques.len() + n];
        let at = try_or_push!(lw.scalar(&fo.at), Expr::zero(), fo.at.span());
        match basis_index(&names, &fo.axis) {
            Ok(c) => forces.push((signal, at, c)),
            Err(e) => errors.push(e),
        }
    }
    let load = |pv: &Vector, signal: u8, c: usize| -> Expr {
        // Kane's active force `F . dvP/du` on the left-hand side.
        pv.0[c]
            .mul(&Expr::atom(Atom::Signal { k: signal, d: 0 }))
            .neg()
    };

    let mut equations = Vec::with_capacity(nf);
    for f in 0..nf {
        let vr = &partial_velocities[f];
        let inertia = vr.dot(&acceleration).truncate(k);
        let mut parts = vec![Contribution {
            site: Site::Body,
            source: "inertia",
            integrand: density.mul(&inertia).truncate(k),
        }];
        for (m, at) in &point_masses {
            parts.push(Contribution {
                site: Site::Point(at.clone()),
                source: "point inertia",
                integrand: m.mul(&inertia).truncate(k),
            });
        }
        parts.push(Contribution {
            site: Site::Body,
            source: "elastic",
            integrand: strain_energy.d_coord(f as u16, 0).truncate(k),
        });
        if !dissipation.is_zero() {
            // Kane's active force of the dissipation is -dR/dqdot; on the
            // left-hand side, next to dU/dq, it is +dR/dqdot.
            parts.push(Contribution {
                site: Site::Body,
                source: "dissipation",
                integrand: dissipation.d_coord(f as u16, 1).truncate(k),
            });
        }
        for (signal, at, c) in &forces {
            parts.push(Contribution {
                site: Site::Point(at.clone()),
                source: "applied load",
                integrand: load(vr, *signal, *c).truncate(k),
            });
        }
        equations.push(parts);
    }

    // The free speeds' equations: Kane's with the partial velocities by the
    // speed. The strain energy and the dissipation do not depend on it.
    let rigid = lower_rigid_bodies(&lw, model, &names, &mut errors);
    let mut free_partial_velocities = Vec::new();
    let mut free_equations = Vec::new();
    for fm in &names.free {
        let pv = velocity.d_signal(fm.signal, 0).truncate(k);
        let inertia = pv.dot(&acceleration).truncate(k);
        let mut parts = vec![Contribution {
            site: Site::Body,
            source: "inertia",
            integrand: density.mul(&inertia).truncate(k),
        }];
        for (m, at) in &point_masses {
            parts.push(Contribution {
                site: Site::Point(at.clone()),
                source: "point inertia",
                integrand: m.mul(&inertia).truncate(k),
            });
        }
        for (signal, at, c) in &forces {
            parts.push(Contribution {
                site: Site::Point(at.clone()),
                source: "applied load",
                integrand: load(&pv, *signal, *c).truncate(k),
            });
        }
        for rb in &rigid {
            parts.push(Contribution {
                site: Site::Rigid,
                source: "rigid inertia",
                integrand: rb.generalized_inertia(&w, &v, fm.signal),
            });
            for (signal, c) in &rb.torques {
                let pw = w.d_signal(fm.signal, 0);
                parts.push(Contribution {
                    site: Site::Rigid,
                    source: "applied load",
                    integrand: load(&pw, *signal, *c),
                });
            }
        }
        free_partial_velocities.push(pv);
        free_equations.push(parts);
    }

    if crate::sym::take_overflow() {
        errors.push(overflow_error(model.body.name.span));
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    Ok(Kinematics {
        order,
        names,
        upper,
        density,
        displacement: u,
        velocity,
        partial_velocities,
        acceleration,
        strain_energy,
        dissipation,
        equations,
        free_partial_velocities,
        free_equations,
        hand,
    })
}

/// The basis index of an axis name.
fn basis_index(names: &Names, axis: &ast::Name) -> Result<usize, DeriveError> {
    names
        .basis
        .iter()
        .position(|b| *b == axis.text)
        .ok_or_else(|| DeriveError {
            message: format!("`{}` is not a basis vector of the frame", axis.text),
            span: axis.span,
        })
}

/// A rigid body fixed in the frame, lowered.
struct Rigid {
    /// Inertia dyadic about the mass centre, in the frame's basis.
    inertia: [[Expr; 3]; 3],
    /// Mass.
    mass: Expr,
    /// Mass centre relative to O.
    centre: Vector,
    /// Torques on it: (input signal, axis).
    torques: Vec<(u8, usize)>,
}

impl Rigid {
    /// `I . a`.
    fn apply(&self, a: &Vector) -> Vector {
        let mut out = Vector::zero();
        for r in 0..3 {
            let mut e = Expr::zero();
            for c in 0..3 {
                e = e.add(&self.inertia[r][c].mul(&a.0[c]));
            }
            out.0[r] = e;
        }
        out
    }

    /// The left-hand side of Kane's equation for the speed `signal` (minus
    /// the generalized inertia force `F*`): `(d omega / d u) . (I . alpha +
    /// omega x I . omega) + m (d vC / d u) . aC`, with `omega = w` (the body
    /// is fixed in the frame), `alpha = dA(w)/dt` and `vC = vO + w x c`.
    fn generalized_inertia(&self, w: &Vector, v: &Vector, signal: u8) -> Expr {
        let alpha = w.d_time_a();
        let moment = self.apply(&alpha).add(&w.cross(&self.apply(w)));
        let rot = w.d_signal(signal, 0).dot(&moment);
        let vc = v.add(&w.cross(&self.centre));
        let ac = vc.d_time_n(w);
        let tr = vc.d_signal(signal, 0).dot(&ac).mul(&self.mass);
        rot.add(&tr)
    }
}

/// Lower the rigid bodies (inertia, mass, centre, torques).
fn lower_rigid_bodies(
    lw: &Lowerer<'_>,
    model: &ast::Model,
    names: &Names,
    errors: &mut Vec<DeriveError>,
) -> Vec<Rigid> {
    let mut out = Vec::new();
    for rb in &model.rigid_bodies {
        let mut inertia: [[Expr; 3]; 3] = Default::default();
        for item in &rb.inertia {
            match item {
                ast::Inertia::About { moment, axis, .. } => {
                    match (lw.scalar(moment), basis_index(names, axis)) {
                        (Ok(j), Ok(c)) => inertia[c][c] = inertia[c][c].add(&j),
                        (Err(e), _) | (_, Err(e)) => errors.push(e),
                    }
                }
                ast::Inertia::Dyadic { components, .. } => {
                    let pos = [(0, 0), (1, 1), (2, 2), (0, 1), (1, 2), (2, 0)];
                    for (e, (r, c)) in components.iter().zip(pos) {
                        match lw.scalar(e) {
                            Ok(x) => {
                                inertia[r][c] = inertia[r][c].add(&x);
                                if r != c {
                                    inertia[c][r] = inertia[c][r].add(&x);
                                }
                            }
                            Err(e) => errors.push(e),
                        }
                    }
                }
            }
        }
        let (mass, centre) = match &rb.mass {
            Some(m) => {
                let mass = lw.scalar(&m.mass).unwrap_or_else(|e| {
                    errors.push(e);
                    Expr::zero()
                });
                let centre = match &m.at {
                    Some(c) => lw.vector(c).unwrap_or_else(|e| {
                        errors.push(e);
                        Vector::zero()
                    }),
                    None => Vector::zero(),
                };
                (mass, centre)
            }
            None => (Expr::zero(), Vector::zero()),
        };
        let mut torques = Vec::new();
        for (n, t) in model.torques.iter().enumerate() {
            if t.body != rb.name {
                continue;
            }
            match basis_index(names, &t.axis) {
                Ok(c) => torques.push((names.inputs[n], c)),
                Err(e) => errors.push(e),
            }
        }
        out.push(Rigid {
            inertia,
            mass,
            centre,
            torques,
        });
    }
    out
}
