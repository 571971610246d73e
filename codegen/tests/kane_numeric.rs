//! An independent check of the symbolic derivation: the derived, linearized
//! equations are evaluated numerically (kernels by the runtime's
//! quadrature) and compared with a direct numerical evaluation of Kane's
//! equations for the same beam:
//!
//! `R_i = int rho (dvP/dqdot_i) . aP dx + m_tip (dvP/dqdot_i . aP)(L) + dU/dq_i`
//!
//! where the kinematics are computed pointwise from the textbook vector
//! formulas (`vP = vO + w x (r + u) + dA(u)/dt`,
//! `aP = aO + dw x (r + u) + w x (w x (r + u)) + 2 w x dA(u)/dt + dA2(u)/dt2`),
//! the partial velocities by differencing `vP` in the generalized speeds,
//! and `dU/dq` by differencing the strain energy. Nothing of the symbolic
//! engine is used on this side.
//!
//! `R` is a polynomial of degree at most 3 in a scaling `e` of
//! `(q, qdot, qddot)`, so its linear part is extracted exactly (up to
//! round-off) by the 4-point stencil `[8(R(e)-R(-e)) - (R(2e)-R(-2e))]/(12e)`,
//! and its value at zero is the (exact-in-motion) forcing.
//!
//! Tolerance: 1e-9 relative to the largest contribution in the row (the
//! issue's figure); both sides integrate to ~1e-13.

use kanegen::ir::{DerivedSystem, TermKind};
use kanegen_runtime::assemble::{KernelContext, kernel_matrix};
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
            // u1 = s - 1/2 int (u2'^2 + u3'^2): its rates by the chain rule.
            let mut g = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            for (k, &x) in self.grid.nodes().iter().enumerate() {
                for f in 1..3 {
                    let (a, b, c) = (
                        self.field(f, &st.q[f], x, 1),
                        self.field(f, &st.qd[f], x, 1),
                        self.field(f, &st.qdd[f], x, 1),
                    );
                    g[0][k] += 0.5 * a * a;
                    g[1][k] += a * b;
                    g[2][k] += b * b + a * c;
                }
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

    fn strain_energy(&self, st: &State) -> f64 {
        self.grid.integrate(|x| {
            let s1 = self.field(0, &st.q[0], x, 1);
            let b2 = self.field(1, &st.q[1], x, 2);
            let b3 = self.field(2, &st.q[2], x, 2);
            0.5 * (EA * s1 * s1 + EIZZ * b2 * b2 + EIYY * b3 * b3)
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
                // dU/dq by a central difference (U is quadratic: exact).
                let h = 1e-3;
                let mut up = st.scaled(1.0);
                up.q[f][i] += h;
                let mut dn = st.scaled(1.0);
                dn.q[f][i] -= h;
                let elastic = (self.strain_energy(&up) - self.strain_energy(&dn)) / (2.0 * h);
                out[f].push(inertia + elastic);
            }
        }
        out
    }
}

/// The derived equations' left-hand side minus right-hand side.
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
            match &t.coordinate {
                None => {
                    let k = kernel_matrix(&t.kernel, &eq.field, None, ctx).unwrap();
                    for i in 0..rows {
                        r[i] -= mf * k[(i, 0)];
                    }
                }
                Some(c) => {
                    let b = fidx(&c.field);
                    let cols = ctx.field(&c.field).map_or(0, |f| f.count);
                    if cols == 0 {
                        continue;
                    }
                    let k = kernel_matrix(&t.kernel, &eq.field, Some(&c.field), ctx).unwrap();
                    let z = match c.order {
                        0 => &st.q[b],
                        1 => &st.qd[b],
                        _ => &st.qdd[b],
                    };
                    for i in 0..rows {
                        for j in 0..cols {
                            r[i] += mf * k[(i, j)] * z[j];
                        }
                    }
                }
            }
            assert!(t.kind != TermKind::Mass || t.motion.is_constant());
        }
        out[a] = r;
    }
    out
}

fn run(v: Variant, counts: [usize; 3], seed: u64) {
    let d = kanegen::derive_source(&source(v), "variant").unwrap_or_else(|e| panic!("{e}"));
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
    // Linear part by the exact 4-point stencil, plus the value at zero.
    let e = 0.5;
    let r = |s: f64| beam.residual(v, &m, &st.scaled(s));
    let (rp1, rm1, rp2, rm2, r0) = (r(e), r(-e), r(2.0 * e), r(-2.0 * e), r(0.0));
    let derived = derived_residual(sys, &ctx, &m, &st, &fields);
    for f in 0..3 {
        for i in 0..counts[f] {
            let lin = (8.0 * (rp1[f][i] - rm1[f][i]) - (rp2[f][i] - rm2[f][i])) / (12.0 * e);
            let direct = r0[f][i] + lin;
            let scale = r0[f][i].abs().max(lin.abs()).max(1e-300);
            let rel = (derived[f][i] - direct).abs() / scale;
            assert!(
                rel < 1e-9,
                "field {} row {i}: derived {} vs direct {} (relative {rel:e})",
                fields[f],
                derived[f][i],
                direct
            );
        }
    }
}

#[test]
fn cl_matches_direct_kane_evaluation() {
    run(
        Variant {
            hdv: false,
            hub: 0.0,
            tip_mass: 0.0,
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
        },
        [2, 2, 1],
        5,
    );
}
