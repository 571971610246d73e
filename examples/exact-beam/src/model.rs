//! The discretized beam: a uniform cantilever of ANCF elements described in
//! the moving frame A, its constant mass matrix, the frame's inertia
//! matrices, and the elastic forces with their tangent stiffness.
//!
//! # Coordinates and the clamp
//! Positions are written in frame A relative to the base point O:
//! `r_N(X, t) = r_O(t) + R(theta(t)) rho(X, t)`, and `rho` is interpolated
//! by cubic Hermite functions of the nodal values `rho_k` and gradients
//! `rho_X,k`. Node `k` carries four coordinates, `[rho_1, rho_2, rho_X1,
//! rho_X2]` at index `4k..4k+4`.
//!
//! The clamp at X = 0 then reads `rho(0) = 0` and `rho_X(0)` along a1, i.e.
//! `rho_X2(0) = 0`: three constant, linear constraints, so the constrained
//! coordinates are simply zero and drop out. The root stretch
//! `rho_X1(0) = |r_X(0)|` stays a free coordinate: prescribing it to 1 would
//! add a fourth constraint (zero axial strain at the root) that the
//! continuum clamp does not impose and that would make the root section
//! artificially rigid in tension, e.g. under the centrifugal load of a
//! spin-up.
//!
//! Writing the equations in A instead of N keeps the transformation exact
//! (nothing is linearized) and turns the prescribed motion into known
//! inertia terms instead of time-dependent constraint values; see
//! the residual in `integrate.rs`.

use nalgebra::{DMatrix, DVector};
use std::num::NonZeroUsize;

use crate::Error;
use crate::element::{Hermite, density};

/// Gauss points per element. The strain energy density is rational in the
/// coordinates; five points integrate the linearized (polynomial) stiffness
/// and the mass exactly and the nonlinear energy to far below the mesh
/// error (checked by the mesh-convergence test).
pub const GAUSS_POINTS: usize = 5;

/// A uniform beam.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Beam {
    /// `L`, m.
    pub length: f64,
    /// `rho`, mass per unit length, kg/m.
    pub rho: f64,
    /// `EA`, N.
    pub ea: f64,
    /// `EI`, N m^2.
    pub ei: f64,
}

impl Beam {
    /// The seed paper's beam (Kane, Ryan & Banerjee 1987): L = 10 m,
    /// rho = 1.2 kg/m, EA = 2.8e7 N, EI = 1.4e4 N m^2.
    #[must_use]
    pub fn seed() -> Beam {
        Beam {
            length: 10.0,
            rho: 1.2,
            ea: 2.8e7,
            ei: 1.4e4,
        }
    }

    /// Refuse a property that is not a positive finite number.
    ///
    /// # Errors
    /// [`Error::Input`] naming the property.
    pub fn check(&self) -> Result<(), Error> {
        for (name, v) in [
            ("length", self.length),
            ("rho", self.rho),
            ("ea", self.ea),
            ("ei", self.ei),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Input(format!(
                    "beam property `{name}` = {v}: it must be a positive finite number"
                )));
            }
        }
        Ok(())
    }
}

/// Elastic forces and tangent stiffness on the free coordinates.
pub struct Elastic {
    /// The strain energy `U`.
    pub energy: f64,
    /// `dU/dq`.
    pub force: DVector<f64>,
    /// `d2U/dq2`.
    pub stiffness: DMatrix<f64>,
}

/// The discretized cantilever.
#[derive(Clone, Debug)]
pub struct Model {
    beam: Beam,
    elements: usize,
    le: f64,
    /// Shape functions and weights (already times `le`) per Gauss point.
    points: Vec<(Hermite, f64)>,
    /// Global index of each free coordinate.
    free: Vec<usize>,
    /// Free index of each global coordinate (`None`: clamped to zero).
    slot: Vec<Option<usize>>,
    mass: DMatrix<f64>,
    /// `(M_s kron J)` on the free coordinates: `int rho S^T J S dX`, the
    /// matrix of the Coriolis and angular-acceleration terms.
    mass_j: DMatrix<f64>,
    /// `int rho S^T e_c dX` for c = a1, a2: the generalized inertia force of a
    /// unit acceleration of the base point along a_c (columns).
    translation: DMatrix<f64>,
}

impl Model {
    /// `elements` equal elements over the beam.
    ///
    /// # Errors
    /// [`Error::Input`] for an invalid beam or a zero element count.
    pub fn new(beam: Beam, elements: usize) -> Result<Model, Error> {
        beam.check()?;
        if elements == 0 {
            return Err(Error::Input(
                "the mesh needs at least one element (got 0)".into(),
            ));
        }
        let le = beam.length / elements as f64;
        let rule = gauss_quad::legendre::GaussLegendre::new(
            NonZeroUsize::new(GAUSS_POINTS).expect("GAUSS_POINTS > 0"),
        );
        let points: Vec<(Hermite, f64)> = rule
            .as_node_weight_pairs()
            .iter()
            .map(|(x, w)| (Hermite::at(0.5 * (x + 1.0), le), 0.5 * w * le))
            .collect();
        let n_global = 4 * (elements + 1);
        // Clamped: rho_1(0), rho_2(0), rho_X2(0).
        let clamped = [0, 1, 3];
        let free: Vec<usize> = (0..n_global).filter(|i| !clamped.contains(i)).collect();
        let mut slot = vec![None; n_global];
        for (k, g) in free.iter().enumerate() {
            slot[*g] = Some(k);
        }
        // Scalar Hermite mass matrix (value/slope per node), then M = Ms kron I2
        // and Ms kron J on the global coordinates (index 2 s + c).
        let ns = 2 * (elements + 1);
        let mut ms = DMatrix::<f64>::zeros(ns, ns);
        for e in 0..elements {
            for (h, w) in &points {
                for i in 0..4 {
                    for j in 0..4 {
                        ms[(2 * e + i, 2 * e + j)] += beam.rho * w * h.s[i] * h.s[j];
                    }
                }
            }
        }
        let mut m_full = DMatrix::<f64>::zeros(n_global, n_global);
        let mut mj_full = DMatrix::<f64>::zeros(n_global, n_global);
        for s in 0..ns {
            for t in 0..ns {
                let v = ms[(s, t)];
                m_full[(2 * s, 2 * t)] = v;
                m_full[(2 * s + 1, 2 * t + 1)] = v;
                // J = [[0, -1], [1, 0]]
                mj_full[(2 * s, 2 * t + 1)] = -v;
                mj_full[(2 * s + 1, 2 * t)] = v;
            }
        }
        let nf = free.len();
        let pick = |m: &DMatrix<f64>| DMatrix::from_fn(nf, nf, |i, j| m[(free[i], free[j])]);
        let mass = pick(&m_full);
        let mass_j = pick(&mj_full);
        // A rigid translation d: every nodal position d, every gradient 0.
        let translation = DMatrix::from_fn(nf, 2, |i, c| {
            (0..=elements)
                .map(|k| m_full[(free[i], 4 * k + c)])
                .sum::<f64>()
        });
        Ok(Model {
            beam,
            elements,
            le,
            points,
            free,
            slot,
            mass,
            mass_j,
            translation,
        })
    }

    /// The beam.
    #[must_use]
    pub fn beam(&self) -> &Beam {
        &self.beam
    }

    /// The element count.
    #[must_use]
    pub fn elements(&self) -> usize {
        self.elements
    }

    /// The half bandwidth of the mass and stiffness matrices: an element
    /// couples coordinates at most 7 apart (8 per element, 4 shared).
    #[must_use]
    pub fn half_band(&self) -> usize {
        7
    }

    /// The number of free coordinates.
    #[must_use]
    pub fn dofs(&self) -> usize {
        self.free.len()
    }

    /// The constant mass matrix on the free coordinates.
    #[must_use]
    pub fn mass(&self) -> &DMatrix<f64> {
        &self.mass
    }

    /// `int rho S^T J S dX` on the free coordinates.
    #[must_use]
    pub fn mass_j(&self) -> &DMatrix<f64> {
        &self.mass_j
    }

    /// The generalized inertia force of unit base accelerations (2 columns).
    #[must_use]
    pub fn translation(&self) -> &DMatrix<f64> {
        &self.translation
    }

    /// Free index of global coordinate `g`, if it is free.
    #[must_use]
    pub fn slot(&self, global: usize) -> Option<usize> {
        self.slot[global]
    }

    /// Free index of the tip's position component `c` (0: along a1, 1: a2).
    #[must_use]
    pub fn tip(&self, c: usize) -> usize {
        self.slot[4 * self.elements + c].expect("the tip is free")
    }

    /// The undeformed, unstretched beam along a1.
    #[must_use]
    pub fn straight(&self) -> DVector<f64> {
        let mut q = DVector::zeros(self.dofs());
        for k in 0..=self.elements {
            let x = k as f64 * self.le;
            if let Some(i) = self.slot[4 * k] {
                q[i] = x;
            }
            if let Some(i) = self.slot[4 * k + 2] {
                q[i] = 1.0;
            }
        }
        q
    }

    /// The tip displacement in A: `(tip_u1, tip_u2) = rho(L) - (L, 0)`.
    #[must_use]
    pub fn tip_displacement(&self, q: &DVector<f64>) -> [f64; 2] {
        [q[self.tip(0)] - self.beam.length, q[self.tip(1)]]
    }

    fn global(&self, q: &DVector<f64>, g: usize) -> f64 {
        self.slot[g].map_or(0.0, |i| q[i])
    }

    /// Strain energy, elastic forces and tangent stiffness at `q`.
    #[must_use]
    pub fn elastic(&self, q: &DVector<f64>) -> Elastic {
        let n = self.dofs();
        let mut force = DVector::zeros(n);
        let mut stiffness = DMatrix::zeros(n, n);
        let mut energy = 0.0;
        let (ea, ei) = (self.beam.ea, self.beam.ei);
        for e in 0..self.elements {
            let base = 4 * e;
            let mut local = [0.0; 8];
            for (l, v) in local.iter_mut().enumerate() {
                *v = self.global(q, base + l);
            }
            let mut fe = [0.0; 8];
            let mut ke = [[0.0; 8]; 8];
            for (h, w) in &self.points {
                let mut a = [0.0; 2];
                let mut b = [0.0; 2];
                for j in 0..4 {
                    for c in 0..2 {
                        a[c] += h.dx[j] * local[2 * j + c];
                        b[c] += h.dxx[j] * local[2 * j + c];
                    }
                }
                let d = density(a, b, ea, ei);
                energy += w * d.energy;
                // dz/de: z = (a, b), a_c = sum_j dx_j e_{2j+c}.
                let dz = |l: usize| -> [(usize, f64); 2] {
                    let (j, c) = (l / 2, l % 2);
                    [(c, h.dx[j]), (2 + c, h.dxx[j])]
                };
                for l in 0..8 {
                    let zl = dz(l);
                    fe[l] += w * zl.iter().map(|(z, s)| s * d.gradient[*z]).sum::<f64>();
                    for m in 0..8 {
                        let zm = dz(m);
                        let mut v = 0.0;
                        for (zi, si) in &zl {
                            for (zj, sj) in &zm {
                                v += si * sj * d.hessian[*zi][*zj];
                            }
                        }
                        ke[l][m] += w * v;
                    }
                }
            }
            for l in 0..8 {
                let Some(i) = self.slot[base + l] else {
                    continue;
                };
                force[i] += fe[l];
                for m in 0..8 {
                    if let Some(j) = self.slot[base + m] {
                        stiffness[(i, j)] += ke[l][m];
                    }
                }
            }
        }
        Elastic {
            energy,
            force,
            stiffness,
        }
    }

    /// The natural frequencies at rest (rad/s, ascending), axial and
    /// bending separately: the linearization about the straight beam
    /// decouples the a1 components (axial) from the a2 components (bending).
    ///
    /// # Errors
    /// [`Error::Numerics`] if the mass matrix is not positive definite.
    pub fn frequencies_at_rest(&self) -> Result<(Vec<f64>, Vec<f64>), Error> {
        let k = self.elastic(&self.straight()).stiffness;
        let component = |c: usize| -> Result<Vec<f64>, Error> {
            let idx: Vec<usize> = (0..self.dofs())
                .filter(|i| self.free[*i] % 2 == c)
                .collect();
            let n = idx.len();
            let kc = DMatrix::from_fn(n, n, |i, j| k[(idx[i], idx[j])]);
            let mc = DMatrix::from_fn(n, n, |i, j| self.mass[(idx[i], idx[j])]);
            generalized_frequencies(&kc, &mc)
        };
        Ok((component(0)?, component(1)?))
    }

    /// Static equilibrium under a dead tip force `(p1, p2)` (components in
    /// A), reached in `increments` equal load steps from the straight beam by
    /// Newton's method.
    ///
    /// # Errors
    /// [`Error::Input`] for zero increments; [`Error::Numerics`] if Newton
    /// fails in a load step.
    pub fn static_tip_load(&self, p: [f64; 2], increments: usize) -> Result<DVector<f64>, Error> {
        if increments == 0 {
            return Err(Error::Input(
                "a static solve needs at least one load increment".into(),
            ));
        }
        let mut q = self.straight();
        for step in 1..=increments {
            let frac = step as f64 / increments as f64;
            let mut load = DVector::zeros(self.dofs());
            load[self.tip(0)] = frac * p[0];
            load[self.tip(1)] = frac * p[1];
            let mut converged = false;
            for _ in 0..50 {
                let el = self.elastic(&q);
                let r = &el.force - &load;
                let dq =
                    crate::band::solve(&el.stiffness, self.half_band(), &r).ok_or_else(|| {
                        Error::Numerics(format!("singular stiffness in load step {step}"))
                    })?;
                q -= &dq;
                if dq.amax() <= 1e-13 * self.beam.length {
                    converged = true;
                    break;
                }
            }
            if !converged {
                return Err(Error::Numerics(format!(
                    "Newton did not converge in load step {step} of {increments}: use more increments"
                )));
            }
        }
        Ok(q)
    }
}

/// `sqrt` of the eigenvalues of `K phi = w^2 M phi` (ascending), by a
/// Cholesky reduction to a symmetric standard problem.
fn generalized_frequencies(k: &DMatrix<f64>, m: &DMatrix<f64>) -> Result<Vec<f64>, Error> {
    let chol = m
        .clone()
        .cholesky()
        .ok_or_else(|| Error::Numerics("the mass matrix is not positive definite".into()))?;
    let l = chol.l();
    let linv = l
        .clone()
        .try_inverse()
        .ok_or_else(|| Error::Numerics("singular Cholesky factor".into()))?;
    let a = &linv * k * linv.transpose();
    let a = 0.5 * (&a + a.transpose());
    let mut w: Vec<f64> = a
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .map(|l| l.max(0.0).sqrt())
        .collect();
    w.sort_by(f64::total_cmp);
    Ok(w)
}
