//! The syntax tree of a model description, as the `parse` phase produces it
//! and the `check` and `derive` phases read it. Every node keeps the
//! [`Span`] of its source so that any later phase can point at it.

use proc_macro2::Span;

/// A name with the place it was written.
#[derive(Clone, Debug)]
pub struct Name {
    /// The identifier text.
    pub text: String,
    /// Where it was written.
    pub span: Span,
}

impl PartialEq for Name {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text
    }
}

/// Binary operators of the expression language. `^` is exponentiation and
/// binds tighter than `*` and `/` (unlike Rust's `^`), and is right-associative.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*` (scalar times scalar, scalar times vector)
    Mul,
    /// `/` (by a scalar made of constants and numbers)
    Div,
    /// `^` with a non-negative integer literal exponent
    Pow,
}

/// An expression, scalar or vector; which one is decided by the `check` phase.
#[derive(Clone, Debug)]
pub enum Expr {
    /// An integer or decimal literal, kept exact as `num/den`
    /// (`0.5` is `1/2`, `1e-3` is `1/1000`).
    Number {
        /// Numerator.
        num: i64,
        /// Denominator (positive).
        den: i64,
        /// Where it was written.
        span: Span,
    },
    /// A reference to a constant, signal, field, let-binding, basis vector,
    /// the spatial variable, the frame's vectors (`w`, `vO`), or the body's
    /// generic-point names.
    Ident(Name),
    /// Unary minus.
    Neg {
        /// Operand.
        expr: Box<Expr>,
        /// Span of the `-`.
        span: Span,
    },
    /// A binary operation.
    Binary {
        /// Operator.
        op: BinOp,
        /// Left operand.
        lhs: Box<Expr>,
        /// Right operand.
        rhs: Box<Expr>,
        /// Span of the operator.
        span: Span,
    },
    /// A built-in function applied to arguments:
    ///
    /// | call | meaning |
    /// |---|---|
    /// | `int(a, b, f)` | `int_a^b f ds` over the body's spatial variable (`a` is `0`, `b` is the variable or the domain's upper end) |
    /// | `d(f, x)`, `d(f, x, n)` | `n`-th partial derivative in the spatial variable |
    /// | `dt_A(v)` | time derivative in the moving frame A |
    /// | `dt_N(v)` | time derivative in the inertial frame N (`dt_A(v) + cross(w, v)`) |
    /// | `cross(a, b)`, `dot(a, b)` | vector products |
    /// | `phi(f, i)` | mode function `i` of field `f` (hand-stated partial velocities) |
    Call {
        /// Function name.
        func: Name,
        /// Arguments.
        args: Vec<Expr>,
        /// Span of the whole call.
        span: Span,
    },
}

impl Expr {
    /// The span to point at for this expression.
    #[must_use]
    pub fn span(&self) -> Span {
        match self {
            Expr::Number { span, .. }
            | Expr::Neg { span, .. }
            | Expr::Binary { span, .. }
            | Expr::Call { span, .. } => *span,
            Expr::Ident(n) => n.span,
        }
    }
}

/// A whole model description.
#[derive(Clone, Debug)]
pub struct Model {
    /// `model NAME;` (first item).
    pub name: Name,
    /// Optional doc string after the name: `model hdv "Hybrid ...";`.
    pub title: Option<String>,
    /// The moving frame.
    pub frame: Frame,
    /// `constants L, rho, EA;` (may appear several times; concatenated).
    pub constants: Vec<Name>,
    /// The continuum body.
    pub body: Body,
    /// `accurate_to order K;`: the highest order of the equations that the
    /// description's kinematics and strain energy are accurate enough for
    /// (they must be exact to degree `K + 1` in the deformation). `None`
    /// means 1, the linearized equations.
    pub accuracy: Option<Accuracy>,
    /// Rigid bodies fixed in the frame (`rigid hub in A { ... }`).
    pub rigid_bodies: Vec<RigidBody>,
    /// Applied torques on rigid bodies (`torque T about a3 on hub;`).
    pub torques: Vec<Torque>,
}

/// `free w3 angle theta3;` (or `free v1 position x1;`) inside the frame: the
/// component is a generalized speed of the system, not a prescribed signal,
/// and the named angle (position) its generalized coordinate.
#[derive(Clone, Debug)]
pub struct FreeDecl {
    /// The component signal made free (`w3`).
    pub speed: Name,
    /// `angle` or `position`, as written.
    pub keyword: Name,
    /// The generalized coordinate's name (`theta3`).
    pub coordinate: Name,
    /// The whole item.
    pub span: Span,
}

/// ```text
/// rigid hub in A {
///     inertia J about a3;                       // a principal moment, or
///     inertia = (I11, I22, I33, I12, I23, I31);  // the whole dyadic (3 or 6)
///     mass m_hub at c * a1;                     // optional, centre of mass
/// }
/// ```
#[derive(Clone, Debug)]
pub struct RigidBody {
    /// Body name.
    pub name: Name,
    /// The frame it is fixed in.
    pub frame: Name,
    /// Inertia items (about its mass centre, in the frame's basis).
    pub inertia: Vec<Inertia>,
    /// Mass and centre of mass (relative to the base point O), if given.
    pub mass: Option<RigidMass>,
    /// The `rigid` keyword.
    pub span: Span,
}

/// An inertia item of a [`RigidBody`].
#[derive(Clone, Debug)]
pub enum Inertia {
    /// `inertia J about a3;`: the moment about a basis axis.
    About {
        /// The moment (an expression of constants).
        moment: Expr,
        /// The basis vector.
        axis: Name,
        /// The whole item.
        span: Span,
    },
    /// `inertia = (I11, I22, I33[, I12, I23, I31]);`
    Dyadic {
        /// The components.
        components: Vec<Expr>,
        /// The whole item.
        span: Span,
    },
}

/// `mass m at c;` of a rigid body (`at` optional: the base point O).
#[derive(Clone, Debug)]
pub struct RigidMass {
    /// The mass (an expression of constants).
    pub mass: Expr,
    /// The centre of mass, a vector of constants and basis vectors.
    pub at: Option<Expr>,
    /// The whole item.
    pub span: Span,
}

/// `torque T about a3 on hub;`: an input torque `T(t) a3` on a rigid body.
#[derive(Clone, Debug)]
pub struct Torque {
    /// The input signal's name.
    pub input: Name,
    /// The basis vector it acts about.
    pub axis: Name,
    /// The rigid body it acts on.
    pub body: Name,
    /// The whole item.
    pub span: Span,
}

/// `force F at L along a2;` inside the body: an input force `F(t) a2` at the
/// body point `x = L` (a follower force, fixed in the frame's directions).
#[derive(Clone, Debug)]
pub struct Force {
    /// The input signal's name.
    pub input: Name,
    /// Where along the body (an expression of constants).
    pub at: Expr,
    /// The basis vector it acts along.
    pub axis: Name,
    /// The whole item.
    pub span: Span,
}

/// `accurate_to order 3;` (see [`Model::accuracy`]).
#[derive(Clone, Debug)]
pub struct Accuracy {
    /// The declared order.
    pub order: u8,
    /// Where it is declared (the whole item).
    pub span: Span,
}

impl Model {
    /// The order the description declares itself accurate to (1 without an
    /// `accurate_to` item).
    #[must_use]
    pub fn accurate_order(&self) -> u8 {
        self.accuracy.as_ref().map_or(1, |a| a.order)
    }
}

/// ```text
/// frame A {
///     basis a1, a2, a3;
///     angular_velocity w = (w1, w2, w3);
///     base_velocity vO = (v1, v2, v3);
/// }
/// ```
/// Each signal's time derivative is implied and named `d` + its name
/// (`dw1`, `dv1`) in audits. `angular_velocity` and `base_velocity` default
/// to the names above when omitted.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Frame name (`A`).
    pub name: Name,
    /// Basis vector names.
    pub basis: [Name; 3],
    /// Name of the angular-velocity vector (`w`).
    pub angular_velocity: Name,
    /// Its components' signal names.
    pub w_components: [Name; 3],
    /// Name of the base-point velocity vector (`vO`).
    pub base_velocity: Name,
    /// Its components' signal names.
    pub v_components: [Name; 3],
    /// Components declared free (`free w3 angle theta3;`).
    pub free: Vec<FreeDecl>,
}

/// ```text
/// body beam on x in 0..L {
///     density rho;
///     field s = axial(mu1);
///     field u2 = bending(mu2);
///     let u1 = s - 1/2 * int(0, x, d(u2, x)^2);
///     displacement u = u1 * a1 + u2 * a2;
///     position r = x * a1;
///     velocity = vO + cross(w, r + u) + dt_A(u);      // or: velocity auto;
///     strain_energy = 1/2 * EA * d(s, x)^2 + 1/2 * EIzz * d(u2, x, 2)^2;
///     dissipation = 1/2 * eta * EIzz * d(dt_A(u2), x, 2)^2;   // optional
///     point_mass m_tip at L;
///     check partial_velocity(u2) = ...;               // or: use partial_velocity(u2) = ...;
///     check acceleration = ...;
/// }
/// ```
#[derive(Clone, Debug)]
pub struct Body {
    /// Body name.
    pub name: Name,
    /// The spatial variable (`x`).
    pub var: Name,
    /// Lower end of the domain (must be `0`).
    pub lower: Expr,
    /// Upper end of the domain (`L`): an expression of constants.
    pub upper: Expr,
    /// Mass per unit length (an expression of constants and `x`).
    pub density: Option<Expr>,
    /// Deformation variables expanded in modes.
    pub fields: Vec<FieldDecl>,
    /// Derived scalar or vector definitions, in order.
    pub lets: Vec<Let>,
    /// The elastic displacement vector `u` (a name and its definition).
    pub displacement: Option<Let>,
    /// Position of the generic point of the undeformed body relative to the
    /// base point O (`r = (R + x) * a1`).
    pub position: Option<Let>,
    /// The velocity of the deformed generic point.
    pub velocity: Option<Velocity>,
    /// Strain energy per unit length.
    pub strain_energy: Option<Expr>,
    /// Rayleigh dissipation function per unit length, a quadratic form in
    /// the rates of the fields (`1/2 * eta * EIzz * d(dt_A(u2), x, 2)^2`):
    /// its generalized active force is `-dR/d(qdot_r)` (see
    /// [`crate::check`] for what is accepted).
    pub dissipation: Option<Expr>,
    /// Point masses attached to the body.
    pub point_masses: Vec<PointMass>,
    /// Hand-stated partial velocities or acceleration.
    pub hand_stated: Vec<HandStated>,
    /// Applied input forces at points of the body.
    pub forces: Vec<Force>,
}

/// `field u2 = bending(mu2);`
#[derive(Clone, Debug)]
pub struct FieldDecl {
    /// Field name.
    pub name: Name,
    /// Mode family name.
    pub family: Name,
    /// Number of modes: a parameter name (`bending(mu2)`) or a literal
    /// (`bending(3)`).
    pub count: ModeCount,
}

/// The mode count of a [`FieldDecl`].
#[derive(Clone, Debug)]
pub enum ModeCount {
    /// A mode-count parameter chosen when kernels are generated (`mu2`).
    Param(Name),
    /// A fixed number of modes written in the description (`3`), with its span.
    Fixed(u32, Span),
}

impl ModeCount {
    /// The span to point at for this count.
    #[must_use]
    pub fn span(&self) -> Span {
        match self {
            ModeCount::Param(n) => n.span,
            ModeCount::Fixed(_, span) => *span,
        }
    }
}

/// `let NAME = EXPR;` (also used for `displacement` and `position`).
#[derive(Clone, Debug)]
pub struct Let {
    /// Bound name.
    pub name: Name,
    /// Definition.
    pub value: Expr,
}

/// How the velocity of the generic point is given.
#[derive(Clone, Debug)]
pub enum Velocity {
    /// `velocity auto;`: the generator composes `vO + w x (r + u) + dA(u)/dt`.
    Auto(Span),
    /// `velocity = EXPR;`
    Given(Expr),
}

/// `point_mass m_tip at L;`
#[derive(Clone, Debug)]
pub struct PointMass {
    /// Mass (an expression of constants).
    pub mass: Expr,
    /// Position along the body (an expression of constants).
    pub at: Expr,
    /// Span of the whole item.
    pub span: Span,
}

/// What a hand-stated item states.
#[derive(Clone, Debug)]
pub enum HandTarget {
    /// `partial_velocity(FIELD)`: `d vP / d qdot_{FIELD, i}`, written with
    /// `phi(FIELD, i)` for the mode function.
    PartialVelocity(Name),
    /// `acceleration`: `aP`.
    Acceleration(Span),
}

/// Whether a hand-stated item is checked against the derivation or used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HandMode {
    /// `check ...`: compare term by term and report differences.
    Check,
    /// `use ...`: take as given instead of deriving.
    Use,
}

/// `check partial_velocity(u2) = EXPR;`
#[derive(Clone, Debug)]
pub struct HandStated {
    /// Check or use.
    pub mode: HandMode,
    /// What is stated.
    pub target: HandTarget,
    /// The stated vector expression.
    pub value: Expr,
    /// Span of the whole item.
    pub span: Span,
}
