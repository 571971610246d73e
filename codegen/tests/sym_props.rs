//! Property tests of the symbolic engine against its numeric meaning
//! ([`kanegen::sym::Evaluator`]):
//!
//! - the derivatives `d_var`, `d_time` and `d_coord` agree with finite
//!   differences (in `x`; along a polynomial trajectory of coordinates and
//!   signals; in one coordinate's value);
//! - building an expression by `add`/`mul`/`pow`/`scale`/
//!   `integrate_from_zero` and vector `cross`/`dot` preserves its value,
//!   order by order in the coordinates: a reference evaluator computes the
//!   same tree numerically, with the engine's truncation at
//!   [`MAX_ORDER`] applied to graded numbers instead of monomials;
//! - linearization error is second order: on the derived HDV model, the
//!   order-1 truncation of `partial velocity . acceleration` differs from the
//!   product of the factors' values by `O(eps^2)` when every coordinate is
//!   scaled by `eps`.
//!
//! Case counts are kept small so that the suite runs in a few seconds in a
//! debug build.

use kanegen::sym::{Atom, Env, Evaluator, Expr, Idx, MAX_ORDER, Monomial, Q, Vector};
use kanegen_runtime::modes::{Axial, Cantilever, ModeFamily, Polynomial};
use proptest::prelude::*;

// ---------------------------------------------------------------------------
// A numeric environment: coordinates and signals move along polynomials in
// time, so that their time derivatives are consistent.

/// Degree + 1 of the trajectories.
const TRAJ: usize = 5;

#[derive(Clone)]
struct TestEnv {
    constants: Vec<f64>,
    /// Per signal, polynomial coefficients in `t`.
    signals: Vec<[f64; TRAJ]>,
    /// Per field and mode, polynomial coefficients in `t`.
    coords: Vec<Vec<[f64; TRAJ]>>,
    families: Vec<&'static dyn ModeFamily>,
    length: f64,
    t: f64,
    /// Every coordinate (of any time-derivative order) is scaled by this.
    eps: f64,
    /// `(field, index, order, delta)`: one coordinate value shifted by delta.
    bump: Option<(u16, usize, u8, f64)>,
}

/// `d^order/dt^order sum_j c_j t^j`.
fn poly_d(c: &[f64; TRAJ], t: f64, order: u8) -> f64 {
    let order = usize::from(order);
    (order..TRAJ)
        .map(|j| {
            let falling: f64 = (0..order).map(|m| (j - m) as f64).product();
            c[j] * falling * t.powi((j - order) as i32)
        })
        .sum()
}

/// A small deterministic generator, so that one proptest `u64` fixes a whole
/// environment.
struct Lcg(u64);

impl Lcg {
    /// Uniform in `[-1, 1)`.
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

static AXIAL: Axial = Axial;
static CANTILEVER: Cantilever = Cantilever;
static POLYNOMIAL: Polynomial = Polynomial;

impl TestEnv {
    fn new(seed: u64, families: Vec<&'static dyn ModeFamily>, counts: &[usize]) -> TestEnv {
        let mut r = Lcg(seed ^ 0x9e37_79b9_7f4a_7c15);
        let traj = |r: &mut Lcg| {
            let mut c = [0.0; TRAJ];
            for (j, v) in c.iter_mut().enumerate() {
                *v = r.next() / (j + 1) as f64;
            }
            c
        };
        TestEnv {
            // Constant 0 is the length in the HDV model: keep it 1.
            constants: (0..8)
                .map(|k| if k == 0 { 1.0 } else { 1.0 + 0.5 * r.next() })
                .collect(),
            signals: (0..6).map(|_| traj(&mut r)).collect(),
            coords: counts
                .iter()
                .map(|&n| (0..n).map(|_| traj(&mut r)).collect())
                .collect(),
            families,
            length: 1.0,
            t: 0.3,
            eps: 1.0,
            bump: None,
        }
    }

    /// Three fields with different families: axial, cantilever, polynomial.
    fn mixed(seed: u64) -> TestEnv {
        TestEnv::new(seed, vec![&AXIAL, &CANTILEVER, &POLYNOMIAL], &[2, 2, 3])
    }

    fn at_time(&self, t: f64) -> TestEnv {
        TestEnv { t, ..self.clone() }
    }

    fn scaled(&self, eps: f64) -> TestEnv {
        TestEnv {
            eps,
            ..self.clone()
        }
    }

    fn bumped(&self, field: u16, index: usize, order: u8, delta: f64) -> TestEnv {
        TestEnv {
            bump: Some((field, index, order, delta)),
            ..self.clone()
        }
    }
}

impl Env for TestEnv {
    fn constant(&self, id: u16) -> f64 {
        self.constants[usize::from(id)]
    }
    fn signal(&self, k: u8, d: u8) -> f64 {
        poly_d(&self.signals[usize::from(k)], self.t, d)
    }
    fn mode(&self, field: u16, index: usize, deriv: u8, x: f64) -> f64 {
        self.families[usize::from(field)].eval(index, x, self.length, deriv)
    }
    fn coord(&self, field: u16, index: usize, order: u8) -> f64 {
        let mut v = poly_d(
            &self.coords[usize::from(field)][index],
            self.t,
            order.min(TRAJ as u8),
        );
        if let Some((f, i, o, delta)) = self.bump
            && (f, i, o) == (field, index, order)
        {
            v += delta;
        }
        self.eps * v
    }
    fn mode_count(&self, field: u16) -> usize {
        self.coords[usize::from(field)].len()
    }
}

fn evaluator(env: &TestEnv) -> Evaluator<'_, TestEnv> {
    // 2 panels of 8 points: exact for the polynomial family, rounding-level
    // for the trigonometric and hyperbolic ones on [0, 1].
    Evaluator::new(env)
        .and_then(|e| e.with_quadrature(2, 8))
        .expect("quadrature")
}

fn eval(env: &TestEnv, e: &Expr, x: f64) -> f64 {
    evaluator(env).eval(e, &[x]).expect("evaluable")
}

fn eval_i(env: &TestEnv, e: &Expr, x: f64, i: usize) -> f64 {
    evaluator(env)
        .with_index(i)
        .eval(e, &[x])
        .expect("evaluable")
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

// ---------------------------------------------------------------------------
// Random expression trees, built symbolically and evaluated numerically.

#[derive(Clone, Debug)]
enum S {
    Num(i64, i64),
    Const(u16),
    Signal(u8, u8),
    X,
    /// `sum_n d^deriv phi_{f,n}(x) q^(order)_{f,n}`.
    Field(u16, u8, u8),
    Add(Box<S>, Box<S>),
    Mul(Box<S>, Box<S>),
    Pow(Box<S>, u32),
    Scale(Box<S>, i64, i64),
    /// `int_0^x child ds` (the child's `x` is the integration variable).
    Int(Box<S>),
    Dot(Box<V>, Box<V>),
}

#[derive(Clone, Debug)]
enum V {
    Basis(usize, Box<S>),
    Add(Box<V>, Box<V>),
    Cross(Box<V>, Box<V>),
    Scale(Box<V>, Box<S>),
}

impl S {
    fn int_depth(&self) -> usize {
        match self {
            S::Add(a, b) | S::Mul(a, b) => a.int_depth().max(b.int_depth()),
            S::Pow(a, _) | S::Scale(a, _, _) => a.int_depth(),
            S::Int(a) => 1 + a.int_depth(),
            S::Dot(a, b) => a.int_depth().max(b.int_depth()),
            _ => 0,
        }
    }

    fn to_expr(&self) -> Expr {
        match self {
            S::Num(n, d) => Expr::num(Q::new(i128::from(*n), i128::from(*d))),
            S::Const(c) => Expr::atom(Atom::Const(*c)),
            S::Signal(k, d) => Expr::atom(Atom::Signal { k: *k, d: *d }),
            S::X => Expr::atom(Atom::Var(0)),
            S::Field(f, d, o) => field(*f, *d, *o),
            S::Add(a, b) => a.to_expr().add(&b.to_expr()),
            S::Mul(a, b) => a.to_expr().mul(&b.to_expr()),
            S::Pow(a, n) => a.to_expr().pow(*n),
            S::Scale(a, n, d) => a.to_expr().scale(Q::new(i128::from(*n), i128::from(*d))),
            S::Int(a) => a.to_expr().shift_vars(0, 1).integrate_from_zero(1),
            S::Dot(a, b) => a.to_vector().dot(&b.to_vector()),
        }
    }
}

impl V {
    fn int_depth(&self) -> usize {
        match self {
            V::Basis(_, s) => s.int_depth(),
            V::Add(a, b) | V::Cross(a, b) => a.int_depth().max(b.int_depth()),
            V::Scale(a, s) => a.int_depth().max(s.int_depth()),
        }
    }

    fn to_vector(&self) -> Vector {
        match self {
            V::Basis(k, s) => Vector::basis(*k).scale(&s.to_expr()),
            V::Add(a, b) => a.to_vector().add(&b.to_vector()),
            V::Cross(a, b) => a.to_vector().cross(&b.to_vector()),
            V::Scale(a, s) => a.to_vector().scale(&s.to_expr()),
        }
    }
}

/// `sum_n d^deriv phi_{f,n}(x) q^(order)_{f,n}` as the engine writes a field.
fn field(f: u16, deriv: u8, order: u8) -> Expr {
    Expr::from_monomials(vec![Monomial {
        coeff: Q::ONE,
        atoms: vec![
            (
                Atom::Mode {
                    field: f,
                    idx: Idx::Sum(0),
                    deriv,
                    var: 0,
                },
                1,
            ),
            (
                Atom::Coord {
                    field: f,
                    idx: Idx::Sum(0),
                    order,
                },
                1,
            ),
        ],
    }])
}

/// A number split by order in the coordinates, truncated like the engine.
type Graded = [f64; (MAX_ORDER + 1) as usize];

fn g_add(a: Graded, b: Graded) -> Graded {
    std::array::from_fn(|k| a[k] + b[k])
}

fn g_mul(a: Graded, b: Graded) -> Graded {
    std::array::from_fn(|k| (0..=k).map(|j| a[j] * b[k - j]).sum())
}

fn g_scale(a: Graded, s: f64) -> Graded {
    a.map(|v| v * s)
}

fn g_num(v: f64) -> Graded {
    let mut g = [0.0; (MAX_ORDER + 1) as usize];
    g[0] = v;
    g
}

/// The reference: the tree evaluated numerically, without the engine.
struct Reference<'a> {
    env: &'a TestEnv,
    nodes: Vec<f64>,
    weights: Vec<f64>,
}

impl Reference<'_> {
    fn new(env: &TestEnv) -> Reference<'_> {
        let rule = kanegen_runtime::quadrature::gauss_rule(10).expect("rule");
        Reference {
            env,
            nodes: rule.nodes().to_vec(),
            weights: rule.weights().to_vec(),
        }
    }

    fn scalar(&self, s: &S, x: f64) -> Graded {
        let env = self.env;
        match s {
            S::Num(n, d) => g_num(*n as f64 / *d as f64),
            S::Const(c) => g_num(env.constant(*c)),
            S::Signal(k, d) => g_num(env.signal(*k, *d)),
            S::X => g_num(x),
            S::Field(f, d, o) => {
                let v: f64 = (0..env.mode_count(*f))
                    .map(|n| env.mode(*f, n, *d, x) * env.coord(*f, n, *o))
                    .sum();
                [0.0, v, 0.0]
            }
            S::Add(a, b) => g_add(self.scalar(a, x), self.scalar(b, x)),
            S::Mul(a, b) => g_mul(self.scalar(a, x), self.scalar(b, x)),
            S::Pow(a, n) => {
                let a = self.scalar(a, x);
                (0..*n).fold(g_num(1.0), |acc, _| g_mul(acc, a))
            }
            S::Scale(a, n, d) => g_scale(self.scalar(a, x), *n as f64 / *d as f64),
            S::Int(a) => {
                // Two panels, like the evaluator, with another rule.
                let mut acc = g_num(0.0);
                for (lo, hi) in [(0.0, 0.5 * x), (0.5 * x, x)] {
                    let half = 0.5 * (hi - lo);
                    let mid = 0.5 * (hi + lo);
                    for (t, w) in self.nodes.iter().zip(&self.weights) {
                        acc = g_add(acc, g_scale(self.scalar(a, mid + half * t), half * w));
                    }
                }
                acc
            }
            S::Dot(a, b) => {
                let (a, b) = (self.vector(a, x), self.vector(b, x));
                (0..3).fold(g_num(0.0), |acc, k| g_add(acc, g_mul(a[k], b[k])))
            }
        }
    }

    fn vector(&self, v: &V, x: f64) -> [Graded; 3] {
        match v {
            V::Basis(k, s) => {
                let mut out = [g_num(0.0); 3];
                out[*k] = self.scalar(s, x);
                out
            }
            V::Add(a, b) => {
                let (a, b) = (self.vector(a, x), self.vector(b, x));
                std::array::from_fn(|k| g_add(a[k], b[k]))
            }
            V::Cross(a, b) => {
                let (a, b) = (self.vector(a, x), self.vector(b, x));
                std::array::from_fn(|k| {
                    let (i, j) = ((k + 1) % 3, (k + 2) % 3);
                    g_add(g_mul(a[i], b[j]), g_scale(g_mul(a[j], b[i]), -1.0))
                })
            }
            V::Scale(a, s) => {
                let (a, s) = (self.vector(a, x), self.scalar(s, x));
                a.map(|c| g_mul(s, c))
            }
        }
    }
}

fn leaf() -> impl Strategy<Value = S> {
    prop_oneof![
        1 => (1i64..=4, 1i64..=3, any::<bool>())
            .prop_map(|(n, d, neg)| S::Num(if neg { -n } else { n }, d)),
        1 => (0u16..4).prop_map(S::Const),
        1 => (0u8..6, 0u8..2).prop_map(|(k, d)| S::Signal(k, d)),
        1 => Just(S::X),
        4 => (0u16..3, 0u8..3, 0u8..2).prop_map(|(f, d, o)| S::Field(f, d, o)),
    ]
}

fn vector_of(s: BoxedStrategy<S>) -> impl Strategy<Value = V> {
    // A leaf is a full vector `s0 a1 + s1 a2 + s2 a3`.
    let leaf = (s.clone(), s.clone(), s.clone()).prop_map(|(a, b, c)| {
        let basis = |k: usize, s: S| V::Basis(k, Box::new(s));
        V::Add(
            Box::new(V::Add(Box::new(basis(0, a)), Box::new(basis(1, b)))),
            Box::new(basis(2, c)),
        )
    });
    leaf.prop_recursive(2, 4, 2, move |inner| {
        prop_oneof![
            (inner.clone(), inner.clone()).prop_map(|(a, b)| V::Add(Box::new(a), Box::new(b))),
            (inner.clone(), inner.clone()).prop_map(|(a, b)| V::Cross(Box::new(a), Box::new(b))),
            (inner, s.clone()).prop_map(|(a, s)| V::Scale(Box::new(a), Box::new(s))),
        ]
    })
}

fn scalar_tree() -> impl Strategy<Value = S> {
    leaf()
        .prop_recursive(5, 40, 3, |inner| {
            prop_oneof![
                3 => (inner.clone(), inner.clone()).prop_map(|(a, b)| S::Add(Box::new(a), Box::new(b))),
                2 => (inner.clone(), inner.clone()).prop_map(|(a, b)| S::Mul(Box::new(a), Box::new(b))),
                1 => (inner.clone(), 0u32..=3).prop_map(|(a, n)| S::Pow(Box::new(a), n)),
                1 => (inner.clone(), -3i64..=3, 1i64..=3)
                    .prop_map(|(a, n, d)| S::Scale(Box::new(a), n, d)),
                2 => inner.clone().prop_map(|a| S::Int(Box::new(a))),
                1 => (vector_of(inner.clone()), vector_of(inner))
                    .prop_map(|(a, b)| S::Dot(Box::new(a), Box::new(b))),
            ]
        })
        .prop_filter("at most two nested integrals", |s| s.int_depth() <= 2)
}

/// Trees with at least a product and a sum at the top, so that most cases
/// exercise renaming apart, truncation and combination of like terms.
fn rich_tree() -> impl Strategy<Value = S> {
    (scalar_tree(), scalar_tree(), scalar_tree())
        .prop_map(|(a, b, c)| S::Add(Box::new(S::Mul(Box::new(a), Box::new(b))), Box::new(c)))
        .prop_filter("at most two nested integrals", |s| s.int_depth() <= 2)
}

fn vector_tree() -> impl Strategy<Value = V> {
    vector_of(scalar_tree().boxed())
        .prop_filter("at most two nested integrals", |v| v.int_depth() <= 2)
}

/// Expressions whose expansion is too large to evaluate quickly are skipped.
const MAX_TERMS: usize = 300;

// ---------------------------------------------------------------------------
// Properties

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// The expanded expression has the tree's value, order by order.
    #[test]
    fn expansion_preserves_value(s in rich_tree(), seed in any::<u64>(), x in 0.1..0.9f64) {
        let e = s.to_expr();
        prop_assume!(e.terms().len() <= MAX_TERMS);
        let env = TestEnv::mixed(seed);
        let want = Reference::new(&env).scalar(&s, x);
        for k in 0..=MAX_ORDER {
            let got = eval(&env, &e.order_part(k), x);
            prop_assert!(close(got, want[k as usize], 1e-8),
                "order {k}: engine {got} vs reference {} for {s:?}", want[k as usize]);
        }
        // The parts add up, and truncation keeps the lower parts.
        let whole = eval(&env, &e, x);
        prop_assert!(close(whole, want.iter().sum(), 1e-8));
        let t1 = eval(&env, &e.truncate(1), x);
        prop_assert!(close(t1, want[0] + want[1], 1e-8));
    }

    /// Vector expressions (sums, cross products, scalings) keep their value.
    #[test]
    fn vector_ops_preserve_value(v in vector_tree(), seed in any::<u64>(), x in 0.1..0.9f64) {
        let sv = v.to_vector();
        prop_assume!(sv.0.iter().all(|c| c.terms().len() <= MAX_TERMS));
        let env = TestEnv::mixed(seed);
        let want = Reference::new(&env).vector(&v, x);
        for c in 0..3 {
            for k in 0..=MAX_ORDER {
                let got = eval(&env, &sv.0[c].order_part(k), x);
                prop_assert!(close(got, want[c][k as usize], 1e-8),
                    "component {c} order {k}: {got} vs {}", want[c][k as usize]);
            }
        }
    }

    /// `a . (a x b)` vanishes and `a x b = -(b x a)` numerically, through
    /// the truncation (each graded part of the full product is kept whole).
    #[test]
    fn cross_product_identities(a in vector_tree(), b in vector_tree(), seed in any::<u64>(), x in 0.1..0.9f64) {
        let (a, b) = (a.to_vector(), b.to_vector());
        prop_assume!(a.0.iter().chain(&b.0).all(|c| c.terms().len() <= 60));
        let env = TestEnv::mixed(seed);
        let axb = a.cross(&b);
        let triple = eval(&env, &a.dot(&axb), x);
        let scale: f64 = a.0.iter().chain(&b.0).map(|c| eval(&env, c, x).abs()).sum::<f64>();
        prop_assert!(triple.abs() <= 1e-9 * (1.0 + scale.powi(3)), "a.(a x b) = {triple}");
        let sum = axb.add(&b.cross(&a));
        for c in &sum.0 {
            prop_assert!(eval(&env, c, x).abs() <= 1e-9 * (1.0 + scale.powi(2)));
        }
    }

    /// `d_var(0)` agrees with a central difference in `x`.
    #[test]
    fn d_var_matches_central_difference(s in rich_tree(), seed in any::<u64>(), x in 0.1..0.9f64) {
        let e = s.to_expr();
        prop_assume!(e.terms().len() <= MAX_TERMS);
        let env = TestEnv::mixed(seed);
        let h = 1e-5;
        let fd = (eval(&env, &e, x + h) - eval(&env, &e, x - h)) / (2.0 * h);
        let d = eval(&env, &e.d_var(0), x);
        let scale = eval(&env, &e, x).abs();
        prop_assert!((d - fd).abs() <= 1e-5 * (1.0 + scale + d.abs()),
            "d_var {d} vs difference {fd} for {s:?}");
    }

    /// `d_time` agrees with a central difference along a trajectory on which
    /// coordinates and signals are polynomials in time.
    #[test]
    fn d_time_matches_central_difference(s in rich_tree(), seed in any::<u64>(), x in 0.1..0.9f64, t in -0.5..0.5f64) {
        let e = s.to_expr();
        prop_assume!(e.terms().len() <= MAX_TERMS);
        let env = TestEnv::mixed(seed).at_time(t);
        let h = 1e-5;
        let fd = (eval(&env.at_time(t + h), &e, x) - eval(&env.at_time(t - h), &e, x)) / (2.0 * h);
        let d = eval(&env, &e.d_time(), x);
        let scale = eval(&env, &e, x).abs();
        prop_assert!((d - fd).abs() <= 1e-5 * (1.0 + scale + d.abs()),
            "d_time {d} vs difference {fd} for {s:?}");
    }

    /// `d_coord(field, order)` is `d/dq^(order)_{field,i}` with the matched
    /// summation index renamed to the equation index `i`.
    #[test]
    fn d_coord_matches_central_difference(
        s in rich_tree(),
        seed in any::<u64>(),
        x in 0.1..0.9f64,
        pick in any::<prop::sample::Index>(),
        i in 0usize..3,
    ) {
        let e = s.to_expr();
        prop_assume!(e.terms().len() <= MAX_TERMS);
        // Differentiate by a coordinate the expression has.
        let mut coords: Vec<(u16, u8)> = e
            .terms()
            .iter()
            .flat_map(|m| &m.atoms)
            .filter_map(|(a, _)| match a {
                Atom::Coord { field, order, .. } => Some((*field, *order)),
                _ => None,
            })
            .collect();
        coords.sort_unstable();
        coords.dedup();
        prop_assume!(!coords.is_empty());
        let (field, order) = coords[pick.index(coords.len())];
        let env = TestEnv::mixed(seed);
        let i = i % env.mode_count(field);
        // The expression is at most quadratic in the coordinates, so the
        // central difference is exact up to rounding.
        let h = 1e-3;
        let fd = (eval(&env.bumped(field, i, order, h), &e, x)
            - eval(&env.bumped(field, i, order, -h), &e, x)) / (2.0 * h);
        let d = eval_i(&env, &e.d_coord(field, order), x, i);
        let scale = eval(&env, &e, x).abs();
        prop_assert!((d - fd).abs() <= 1e-7 * (1.0 + scale + d.abs()),
            "d_coord {d} vs difference {fd} for {s:?}");
    }
}

// ---------------------------------------------------------------------------
// The derived HDV model.

fn hdv() -> kanegen::Derivation {
    kanegen::derive_model("hdv").expect("hdv derives")
}

fn hdv_env(seed: u64) -> TestEnv {
    TestEnv::new(seed, vec![&AXIAL, &CANTILEVER, &CANTILEVER], &[2, 2, 2])
}

fn omega() -> Vector {
    Vector(std::array::from_fn(|k| {
        Expr::atom(Atom::Signal { k: k as u8, d: 0 })
    }))
}

fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The derived acceleration `dN(vP)/dt` agrees with differences of the
/// velocity along a trajectory (plus `w x vP`), and each derived partial
/// velocity with a difference in the generalized speed.
#[test]
fn hdv_kinematics_match_differences() {
    let d = hdv();
    let kin = &d.kinematics;
    let accel = kin.velocity.d_time_n(&omega());
    for seed in [1u64, 2, 3] {
        let env = hdv_env(seed);
        for x in [0.2, 0.55, 0.9] {
            let h = 1e-5;
            let ev = |e: &TestEnv| evaluator(e).eval_vector(&kin.velocity, &[x]).unwrap();
            let (vp, vm, v0) = (
                ev(&env.at_time(env.t + h)),
                ev(&env.at_time(env.t - h)),
                ev(&env),
            );
            let w = evaluator(&env).eval_vector(&omega(), &[x]).unwrap();
            let wxv = [
                w[1] * v0[2] - w[2] * v0[1],
                w[2] * v0[0] - w[0] * v0[2],
                w[0] * v0[1] - w[1] * v0[0],
            ];
            let a = evaluator(&env).eval_vector(&accel, &[x]).unwrap();
            for c in 0..3 {
                let fd = (vp[c] - vm[c]) / (2.0 * h) + wxv[c];
                assert!(close(a[c], fd, 1e-6), "component {c}: {} vs {fd}", a[c]);
            }
            for (f, pv) in kin.partial_velocities.iter().enumerate() {
                for i in 0..2 {
                    let dq = 1e-3;
                    let up = evaluator(&env.bumped(f as u16, i, 1, dq))
                        .eval_vector(&kin.velocity, &[x])
                        .unwrap();
                    let dn = evaluator(&env.bumped(f as u16, i, 1, -dq))
                        .eval_vector(&kin.velocity, &[x])
                        .unwrap();
                    // The velocity is quadratic in the coordinates, so its
                    // partial velocity is at most linear: the stored
                    // (order-1) one is exact.
                    let got = evaluator(&env).with_index(i).eval_vector(pv, &[x]).unwrap();
                    for c in 0..3 {
                        let fd = (up[c] - dn[c]) / (2.0 * dq);
                        assert!(
                            close(got[c], fd, 1e-7),
                            "field {f} i {i} c {c}: {} vs {fd}",
                            got[c]
                        );
                    }
                }
            }
        }
    }
}

/// Linearization error is second order: the order-1 truncation of the
/// inertia integrand `dvP/dqdot_{f,i} . aP` differs from the product of the
/// (order-2) factors' values by `O(eps^2)` when coordinates scale by `eps`:
/// halving `eps` divides the error by about 4.
#[test]
fn hdv_linearization_error_is_second_order() {
    let d = hdv();
    let kin = &d.kinematics;
    let accel_full = kin.velocity.d_time_n(&omega());
    let nf = kin.partial_velocities.len();
    let pv_full: Vec<Vector> = (0..nf).map(|f| kin.velocity.d_coord(f as u16, 1)).collect();
    let lin: Vec<Expr> = (0..nf)
        .map(|f| kin.partial_velocities[f].dot(&kin.acceleration).truncate(1))
        .collect();
    for seed in [7u64, 8] {
        let env = hdv_env(seed);
        for x in [0.3, 0.8] {
            for f in 0..nf {
                for i in 0..2 {
                    let err = |eps: f64| {
                        let e = env.scaled(eps);
                        let ev = evaluator(&e).with_index(i);
                        let full = dot3(
                            ev.eval_vector(&pv_full[f], &[x]).unwrap(),
                            ev.eval_vector(&accel_full, &[x]).unwrap(),
                        );
                        (full - ev.eval(&lin[f], &[x]).unwrap()).abs()
                    };
                    let (e1, e2, e3) = (err(1e-2), err(5e-3), err(2.5e-3));
                    assert!(e1 < 1e-2, "field {f}: error {e1} at eps 1e-2 is not small");
                    let (r1, r2) = (e1 / e2, e2 / e3);
                    assert!(
                        (3.6..4.4).contains(&r1) && (3.8..4.2).contains(&r2),
                        "field {f} i {i} x {x}: ratios {r1}, {r2} (errors {e1} {e2} {e3})"
                    );
                }
            }
        }
    }
}

/// The elastic integrand `dU'/dq_{f,i}` agrees with a difference of the
/// strain energy density in the coordinate.
#[test]
fn hdv_elastic_integrand_matches_difference() {
    let d = hdv();
    let kin = &d.kinematics;
    let env = hdv_env(11);
    for x in [0.25, 0.75] {
        for (f, parts) in kin.equations.iter().enumerate() {
            let elastic = parts
                .iter()
                .find(|p| p.source == "elastic")
                .expect("elastic part");
            for i in 0..2 {
                let h = 1e-3;
                let u = |e: &TestEnv| eval(e, &kin.strain_energy, x);
                let fd = (u(&env.bumped(f as u16, i, 0, h)) - u(&env.bumped(f as u16, i, 0, -h)))
                    / (2.0 * h);
                // The stored integrand is truncated to first order; the
                // strain energy is quadratic, so its derivative is linear.
                let got = eval_i(&env, &elastic.integrand, x, i);
                assert!(close(got, fd, 1e-7), "field {f} i {i}: {got} vs {fd}");
            }
        }
    }
}

/// Evaluation errors are reported, not panics.
#[test]
fn evaluator_reports_missing_values() {
    let env = TestEnv::mixed(0);
    let ev = evaluator(&env);
    let phi_i = Expr::atom(Atom::Mode {
        field: 0,
        idx: Idx::I,
        deriv: 0,
        var: 0,
    });
    assert_eq!(
        ev.eval(&phi_i, &[0.5]),
        Err(kanegen::sym::EvalError::MissingIndex)
    );
    assert_eq!(
        ev.eval(&Expr::atom(Atom::Var(1)), &[0.5]),
        Err(kanegen::sym::EvalError::UnboundVar(1))
    );
    assert!(matches!(
        evaluator(&env).with_index(7).eval(&phi_i, &[0.5]),
        Err(kanegen::sym::EvalError::IndexOutOfRange { index: 7, .. })
    ));
    // int_0^x s^2 ds = x^3 / 3, and int_0^x int_0^s r dr ds = x^3 / 6.
    let s2 = Expr::atom(Atom::Var(1)).pow(2).integrate_from_zero(1);
    assert!(close(ev.eval(&s2, &[0.6]).unwrap(), 0.072, 1e-13));
    let inner = Expr::atom(Atom::Var(2)).integrate_from_zero(2);
    let outer = inner.integrate_from_zero(1);
    assert!(close(ev.eval(&outer, &[0.6]).unwrap(), 0.036, 1e-13));
}
