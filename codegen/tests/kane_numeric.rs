//! An independent check of the symbolic derivation: the derived equations
//! (to order 1, and to order 3 for HDV) are evaluated numerically (kernels
//! by the runtime's quadrature, as tensors over the indices `i, j, k, l`)
//! and compared with a direct numerical evaluation of Kane's equations for
//! the same beam:
//!
//! `R_i = int rho (dvP/dqdot_i) . aP dx + m_tip (dvP/dqdot_i . aP)(L) + dU/dq_i`
//!
//! where the kinematics are computed pointwise from the textbook vector
//! formulas (`vP = vO + w x (r + u) + dA(u)/dt`,
//! `aP = aO + dw x (r + u) + w x (w x (r + u)) + 2 w x dA(u)/dt + dA2(u)/dt2`),
//! the partial velocities by differencing `vP` in the generalized speeds,
//! and `dU/dq` by differencing the strain energy. Nothing of the symbolic
//! engine is used on this side. For HDV the direct side writes, from the
//! physics (`docs/higher-order.md`), the foreshortening of an inextensible
//! centreline to degree 4, `u1 = s - int (a/2 + a^2/8)` with
//! `a = u2'^2 + u3'^2`, and the bending energy from the curvature to degree
//! 4 (`kappa_z^2 = u2''^2 (1 + u2'^2) + c`,
//! `kappa_y^2 = u3''^2 (1 + u3'^2) + c`, `c = u2' u2'' u3' u3''`);
//! [`series_match_the_closed_forms`] checks
//! these series against the closed forms they expand.
//!
//! `R` is a polynomial of degree at most 7 in a scaling `e` of
//! `(q, qdot, qddot)` (partial velocity of degree 3 times acceleration of
//! degree 4), so its coefficients are extracted exactly (up to round-off)
//! by interpolating 8 samples at Chebyshev nodes; the equations of order `K`
//! must equal the sum of the coefficients of degree `<= K` at `e = 1`. The
//! strain energy (degree 4 in `q`) is differenced by the 4-point stencil
//! `[8(U(h)-U(-h)) - (U(2h)-U(-2h))]/(12h)`, exact for degree 4.
//!
//! Tolerance: 1e-9 relative to the largest coefficient in the row (the
//! issue's figure); both sides integrate to ~1e-13, and the interpolation
//! loses about three digits more.

use kanegen::ir::{DerivedSystem, TermKind};
use kanegen_runtime::assemble::{KernelContext, kernel_tensor};
use kanegen_runtime::modes::{ModeFamily, family_by_name};
use kanegen_runtime::quadrature::CompositeGrid;
use std::collections::BTreeMap;

/// Deterministic pseudo-random numbers in [-1, 1].
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

#[derive(Clone, Copy)]
struct Variant {
    hdv: bool,
    hub: f64,
    tip_mass: f64,
    /// The order of the derived equations compared.
    order: u8,
}

const L: f64 = 10.0;
const RHO: f64 = 1.2;
const EA: f64 = 2.8e5;
const EIZZ: f64 = 1.4e4;
const EIYY: f64 = 0.9e4;

fn source(v: Variant) -> String {
    let mut s = kanegen::models::shipped(if v.hdv { "hdv" } else { "cl" })
        .unwrap()
        .to_string();
    let mut extra = String::new();
    if v.hub != 0.0 {
        s = s.replace("position r = x * a1;", "position r = (R + x) * a1;");
        extra.push_str(", R");
    }
    if v.tip_mass != 0.0 {
        s = s.replacen(
            "    strain_energy =",
            "    point_mass m_tip at L;\n    strain_energy =",
            1,
        );
        extra.push_str(", m_tip");
    }
    s.replace(
        "constants L, rho, EA, EIzz, EIyy;",
        &format!("constants L, rho, EA, EIzz, EIyy{extra};"),
    )
}

struct State {
    /// Per field (axial, u2, u3): q, qd, qdd.
    q: [Vec<f64>; 3],
    qd: [Vec<f64>; 3],
    qdd: [Vec<f64>; 3],
}

impl State {
    fn scaled(&self, e: f64) -> State {
        let s = |v: &[Vec<f64>; 3]| v.clone().map(|f| f.iter().map(|x| x * e).collect());
        State {
            q: s(&self.q),
            qd: s(&self.qd),
            qdd: s(&self.qdd),
        }
    }
}

struct Motion {
    w: [f64; 3],
    dw: [f64; 3],
    v: [f64; 3],
    dv: [f64; 3],
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

struct Beam {
    families: [Box<dyn ModeFamily>; 3],
    counts: [usize; 3],
    grid: CompositeGrid,
}

impl Beam {
    /// `sum_j phi^(d)_j(x) c_j` for field f.
    fn field(&self, f: usize, c: &[f64], x: f64, d: u8) -> f64 {
        (0..self.counts[f])
            .map(|j| self.families[f].eval(j, x, L, d) * c[j])
            .sum()
    }

    /// Displacement and its first two A-frame time derivatives at every grid
    /// node, plus at the tip (last entry).
    fn displacement(&self, v: Variant, st: &State) -> Vec<[[f64; 3]; 3]> {
        let mut xs: Vec<f64> = self.grid.nodes().to_vec();
        xs.push(L);
        let n = self.grid.nodes().len();
        let mut out = vec![[[0.0; 3]; 3]; xs.len()];
        for (k, &x) in xs.iter().enumerate() {
            for f in 0..3 {
                out[k][0][f] = self.field(f, &st.q[f], x, 0);
                out[k][1][f] = self.field(f, &st.qd[f], x, 0);
                out[k][2][f] = self.field(f, &st.qdd[f], x, 0);
            }
        }
        if v.hdv {
            // u1 = s - int g, g = a/2 + a^2/8, a = u2'^2 + u3'^2: its rates
            // by the chain rule, g' = (1/2 + a/4) a', g'' = (1/2 + a/4) a''
            // + a'^2/4.
            let mut g = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            for (k, &x) in self.grid.nodes().iter().enumerate() {
                let (mut a, mut da, mut dda) = (0.0, 0.0, 0.0);
                for f in 1..3 {
                    let (p, b, c) = (
                        self.field(f, &st.q[f], x, 1),
                        self.field(f, &st.qd[f], x, 1),
                        self.field(f, &st.qdd[f], x, 1),
                    );
                    a += p * p;
                    da += 2.0 * p * b;
                    dda += 2.0 * (b * b + p * c);
                }
                g[0][k] = foreshortening(a);
                g[1][k] = (0.5 + a / 4.0) * da;
                g[2][k] = (0.5 + a / 4.0) * dda + da * da / 4.0;
            }
            for order in 0..3 {
                let mut cum = vec![0.0; n];
                self.grid.cumulative(&g[order], &mut cum);
                for k in 0..n {
                    out[k][order][0] -= cum[k];
                }
                out[n][order][0] -= self.grid.integrate_values(&g[order]);
            }
        }
        out
    }

    fn strain_energy(&self, v: Variant, st: &State) -> f64 {
        self.grid.integrate(|x| {
            let s1 = self.field(0, &st.q[0], x, 1);
            let (d2, b2) = (self.field(1, &st.q[1], x, 1), self.field(1, &st.q[1], x, 2));
            let (d3, b3) = (self.field(2, &st.q[2], x, 1), self.field(2, &st.q[2], x, 2));
            if v.hdv {
                let (kz, ky) = curvatures_squared(d2, b2, d3, b3);
                0.5 * (EA * s1 * s1 + EIZZ * kz + EIYY * ky)
            } else {
                0.5 * (EA * s1 * s1 + EIZZ * b2 * b2 + EIYY * b3 * b3)
            }
        })
    }

    /// Kane residuals, per field and row; and the per-row magnitude scale.
    fn residual(&self, v: Variant, m: &Motion, st: &State) -> [Vec<f64>; 3] {
        let n = self.grid.nodes().len();
        let u = self.displacement(v, st);
        let vel = |x: f64, u: &[[f64; 3]; 3]| -> [f64; 3] {
            let r = [v.hub + x, 0.0, 0.0];
            add(add(m.v, cross(m.w, add(r, u[0]))), u[1])
        };
        let acc = |x: f64, u: &[[f64; 3]; 3]| -> [f64; 3] {
            let r = add([v.hub + x, 0.0, 0.0], u[0]);
            let a_o = add(m.dv, cross(m.w, m.v));
            let mut a = add(a_o, cross(m.dw, r));
            a = add(a, cross(m.w, cross(m.w, r)));
            a = add(a, scale(cross(m.w, u[1]), 2.0));
            add(a, u[2])
        };
        let mut out = [vec![], vec![], vec![]];
        for f in 0..3 {
            for i in 0..self.counts[f] {
                // Partial velocity: vP is affine in qdot; difference it.
                let mut bumped = st.scaled(1.0);
                bumped.qd[f][i] += 1.0;
                let ub = self.displacement(v, &bumped);
                let mut integrand = vec![0.0; n];
                let mut xs: Vec<f64> = self.grid.nodes().to_vec();
                xs.push(L);
                let mut tip = 0.0;
                for (k, &x) in xs.iter().enumerate() {
                    let vr = add(vel(x, &ub[k]), scale(vel(x, &u[k]), -1.0));
                    let val = dot(vr, acc(x, &u[k]));
                    if k < n {
                        integrand[k] = RHO * val;
                    } else {
                        tip = v.tip_mass * val;
                    }
                }
                let inertia = self.grid.integrate_values(&integrand) + tip;
                // dU/dq by the 4-point stencil (U has degree 4: exact).
                let h = 1e-2;
                let at = |dq: f64| {
                    let mut b = st.scaled(1.0);
                    b.q[f][i] += dq;
                    self.strain_energy(v, &b)
                };
                let elastic = (8.0 * (at(h) - at(-h)) - (at(2.0 * h) - at(-2.0 * h))) / (12.0 * h);
                out[f].push(inertia + elastic);
            }
        }
        out
    }
}

/// The derived equations' left-hand side minus right-hand side: every term
/// `motion * sum_{j,k,l} kernel[i,j,k,l] c_j p_k p_l` over its factors.
fn derived_residual(
    sys: &DerivedSystem,
    ctx: &KernelContext<'_>,
    m: &Motion,
    st: &State,
    fields: &[&str; 3],
) -> [Vec<f64>; 3] {
    let mut values = [[0.0; 2]; 6];
    for k in 0..3 {
        values[k] = [m.w[k], m.dw[k]];
        values[3 + k] = [m.v[k], m.dv[k]];
    }
    let fidx = |name: &str| fields.iter().position(|f| *f == name).unwrap();
    let mut out = [vec![], vec![], vec![]];
    for eq in &sys.equations {
        let a = fidx(&eq.field);
        let rows = ctx.field(&eq.field).map_or(0, |f| f.count);
        let mut r = vec![0.0; rows];
        if rows == 0 {
            out[a] = r;
            continue;
        }
        for t in &eq.terms {
            let mf = t.motion.eval(&values);
            let factors: Vec<&kanegen::ir::CoordRef> = t.factors().collect();
            if factors
                .iter()
                .any(|c| ctx.field(&c.field).map_or(0, |f| f.count) == 0)
            {
                continue;
            }
            let names: Vec<&str> = factors.iter().map(|c| c.field.as_str()).collect();
            let k = kernel_tensor(&t.kernel, Some(&eq.field), &names, ctx).unwrap();
            // The state vector of each factor, padded to four axes with [1].
            let one = vec![1.0];
            let mut z: Vec<&Vec<f64>> = factors
                .iter()
                .map(|c| {
                    let b = fidx(&c.field);
                    match c.order {
                        0 => &st.q[b],
                        1 => &st.qd[b],
                        _ => &st.qdd[b],
                    }
                })
                .collect();
            while z.len() < 3 {
                z.push(&one);
            }
            let sign = if factors.is_empty() { -1.0 } else { 1.0 };
            for i in 0..rows {
                let mut acc = 0.0;
                for (j, zj) in z[0].iter().enumerate() {
                    for (kk, zk) in z[1].iter().enumerate() {
                        for (l, zl) in z[2].iter().enumerate() {
                            acc += k.get([i, j, kk, l]) * zj * zk * zl;
                        }
                    }
                }
                r[i] += sign * mf * acc;
            }
            assert!(
                t.kind != TermKind::Mass || t.motion.is_constant() || t.degree() > 1,
                "a linear mass term is constant"
            );
        }
        out[a] = r;
    }
    out
}

/// `a/2 + a^2/8`: the foreshortening integrand to degree 4 (`a` = the
/// squared slope), from `1 - sqrt(1 - a) = a/2 + a^2/8 + a^3/16 + ...`.
fn foreshortening(a: f64) -> f64 {
    a / 2.0 + a * a / 8.0
}

/// The squared curvatures to degree 4, `(kappa_z^2, kappa_y^2)`, from the
/// slopes and second derivatives of u2 and u3 (see the module docs).
fn curvatures_squared(d2: f64, b2: f64, d3: f64, b3: f64) -> (f64, f64) {
    let c = d2 * b2 * d3 * b3;
    (b2 * b2 * (1.0 + d2 * d2) + c, b3 * b3 * (1.0 + d3 * d3) + c)
}

/// Coefficients `c_0..c_7` of the degree-7 polynomial through the samples
/// `(e_k, y_k)` (Gaussian elimination with partial pivoting on the
/// Vandermonde system: 8 unknowns, written out rather than pulling in a
/// linear-algebra crate for one solve).
fn poly_coefficients(e: &[f64; 8], y: &[f64; 8]) -> [f64; 8] {
    let mut a = [[0.0; 9]; 8];
    for r in 0..8 {
        for c in 0..8 {
            a[r][c] = e[r].powi(c as i32);
        }
        a[r][8] = y[r];
    }
    for col in 0..8 {
        let p = (col..8)
            .max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))
            .unwrap();
        a.swap(col, p);
        for r in 0..8 {
            if r != col {
                let f = a[r][col] / a[col][col];
                for c in col..9 {
                    a[r][c] -= f * a[col][c];
                }
            }
        }
    }
    std::array::from_fn(|r| a[r][8] / a[r][r])
}

fn run(v: Variant, counts: [usize; 3], seed: u64) {
    let d = kanegen::derive_source_order(&source(v), "variant", v.order)
        .unwrap_or_else(|e| panic!("{e}"));
    let sys = &d.system;
    let fields: [&str; 3] = [
        &sys.fields[0].name,
        &sys.fields[1].name,
        &sys.fields[2].name,
    ];
    let families = [
        family_by_name("axial").unwrap(),
        family_by_name("bending").unwrap(),
        family_by_name("bending").unwrap(),
    ];
    let mut constants = BTreeMap::from([
        ("L".to_string(), L),
        ("rho".to_string(), RHO),
        ("EA".to_string(), EA),
        ("EIzz".to_string(), EIZZ),
        ("EIyy".to_string(), EIYY),
    ]);
    if v.hub != 0.0 {
        constants.insert("R".into(), v.hub);
    }
    if v.tip_mass != 0.0 {
        constants.insert("m_tip".into(), v.tip_mass);
    }
    let mut ctx = KernelContext::new(sys, constants).unwrap();
    for f in 0..3 {
        ctx.add_field(fields[f], families[f].as_ref(), counts[f]);
    }
    let beam = Beam {
        families: [
            family_by_name("axial").unwrap(),
            family_by_name("bending").unwrap(),
            family_by_name("bending").unwrap(),
        ],
        counts,
        grid: CompositeGrid::new(0.0, L, 24, 16).unwrap(),
    };
    let mut rng = Lcg(seed);
    let mut r3 = || [rng.next(), rng.next(), rng.next()];
    let m = Motion {
        w: r3(),
        dw: r3(),
        v: r3(),
        dv: r3(),
    };
    let mut rng = Lcg(seed ^ 0x9e37);
    let mut vecs = |scale: f64| -> [Vec<f64>; 3] {
        [0, 1, 2].map(|f| (0..counts[f]).map(|_| scale * rng.next()).collect())
    };
    let st = State {
        q: vecs(0.05),
        qd: vecs(0.1),
        qdd: vecs(0.3),
    };
    // The residual's coefficients in the scaling e, from 8 Chebyshev nodes.
    let nodes: [f64; 8] =
        std::array::from_fn(|k| (std::f64::consts::PI * (2 * k + 1) as f64 / 16.0).cos());
    let samples: Vec<[Vec<f64>; 3]> = nodes
        .iter()
        .map(|&e| beam.residual(v, &m, &st.scaled(e)))
        .collect();
    let derived = derived_residual(sys, &ctx, &m, &st, &fields);
    let mut compared_nonlinear = false;
    for f in 0..3 {
        for i in 0..counts[f] {
            let y: [f64; 8] = std::array::from_fn(|k| samples[k][f][i]);
            let c = poly_coefficients(&nodes, &y);
            let direct: f64 = c[..=usize::from(v.order)].iter().sum();
            let scale = c[..=usize::from(v.order)]
                .iter()
                .fold(1e-300_f64, |s, x| s.max(x.abs()));
            compared_nonlinear |= v.order > 1 && c[3].abs() > 1e-6 * scale;
            let rel = (derived[f][i] - direct).abs() / scale;
            assert!(
                rel < 1e-9,
                "order {}: field {} row {i}: derived {} vs direct {} (relative {rel:e}; \
                 coefficients {c:?})",
                v.order,
                fields[f],
                derived[f][i],
                direct
            );
        }
    }
    assert!(
        v.order == 1 || compared_nonlinear,
        "the cubic part must be present for the comparison to mean anything"
    );
}

/// The series the direct side uses against the closed forms they expand:
/// `1 - sqrt(1 - a)` for the foreshortening, and for the curvature the
/// planar `u'' / sqrt(1 - u'^2)` and the total
/// `u2''^2 + u3''^2 + (u2' u2'' + u3' u3'')^2 / (1 - a)` (the squared
/// curvature of an inextensible centreline in arc length). Each residual is
/// of degree 6 (relative degree 2 beyond the kept terms): at slopes of 1e-2
/// it must be below a few 1e-12 of the leading term.
#[test]
fn series_match_the_closed_forms() {
    let (d2, b2, d3, b3) = (1.1e-2, 0.7, -0.9e-2, 0.4);
    let a: f64 = d2 * d2 + d3 * d3;
    let exact = 1.0 - (1.0 - a).sqrt();
    // The first neglected term is a^3/16: the difference is that, to 1 %.
    let next = a.powi(3) / 16.0;
    assert!(
        ((exact - foreshortening(a)) / next - 1.0).abs() < 1e-2,
        "{} vs {next}",
        exact - foreshortening(a)
    );
    let (kz, _) = curvatures_squared(d2, b2, 0.0, 0.0);
    let planar = b2 * b2 / (1.0 - d2 * d2);
    assert!(
        (kz - planar).abs() < 2.0 * b2 * b2 * d2.powi(4),
        "{kz} vs {planar}"
    );
    let (kz, ky) = curvatures_squared(d2, b2, d3, b3);
    let total = b2 * b2 + b3 * b3 + (d2 * b2 + d3 * b3).powi(2) / (1.0 - a);
    assert!(
        (kz + ky - total).abs() < 2.0 * (b2 * b2 + b3 * b3) * a * a,
        "{} vs {total}",
        kz + ky
    );
    // The degree-4 correction itself is resolved: dropping it (the order-1
    // energy) misses the planar curvature by far more than the series does.
    let (kz_planar, _) = curvatures_squared(d2, b2, 0.0, 0.0);
    assert!((b2 * b2 - planar).abs() > 1e3 * (kz_planar - planar).abs());
}

#[test]
fn hdv_order_3_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: true,
            hub: 0.0,
            tip_mass: 0.0,
            order: 3,
        },
        [2, 3, 2],
        6,
    );
}

#[test]
fn hdv_order_2_with_hub_and_tip_mass_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: true,
            hub: 1.5,
            tip_mass: 0.4,
            order: 2,
        },
        [1, 2, 2],
        7,
    );
}

#[test]
fn hdv_order_3_with_hub_and_tip_mass_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: true,
            hub: 1.5,
            tip_mass: 0.4,
            order: 3,
        },
        [1, 2, 2],
        8,
    );
}

#[test]
fn cl_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: false,
            hub: 0.0,
            tip_mass: 0.0,
            order: 1,
        },
        [2, 3, 2],
        1,
    );
}

#[test]
fn hdv_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: true,
            hub: 0.0,
            tip_mass: 0.0,
            order: 1,
        },
        [2, 3, 2],
        2,
    );
}

#[test]
fn hdv_with_hub_offset_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: true,
            hub: 1.5,
            tip_mass: 0.0,
            order: 1,
        },
        [1, 3, 2],
        3,
    );
}

#[test]
fn hdv_with_tip_mass_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: true,
            hub: 0.0,
            tip_mass: 0.7,
            order: 1,
        },
        [2, 2, 2],
        4,
    );
}

#[test]
fn cl_with_hub_and_tip_mass_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: false,
            hub: 2.0,
            tip_mass: 0.3,
            order: 1,
        },
        [2, 2, 1],
        5,
    );
}
