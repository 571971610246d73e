//! Fixed-step generalized-alpha time integration (Chung & Hulbert 1993, in
//! the form of Arnold & Bruls 2007 that enforces the equations at the step's
//! end) with a full Newton iteration per step.
//!
//! Hand-written because kanegen's runtime integrators assume a Jacobian
//! that does not depend on the state (its equations are linear in the
//! elastic coordinates), while this beam's tangent stiffness changes with
//! the deformation; and because the stiff axial modes (~760 rad/s and far
//! above in the mesh) want a second-order scheme with controllable
//! numerical damping of the highest frequencies, which is a dozen lines
//! here.
//!
//! The equations of motion in A (see [`crate::model`]):
//! `M qdd + 2 w3 MJ qd + (dw3 MJ - w3^2 M) q + F(q) + T a_O = 0`,
//! where `MJ = int rho S^T J S`, `T = int rho S^T` (the two base-acceleration
//! columns), `F = dU/dq`.

use nalgebra::{DMatrix, DVector};

use crate::Error;
use crate::model::Model;
use crate::motion::{BaseState, Motion};

/// Integration settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// The fixed step, s.
    pub step: f64,
    /// The spectral radius at infinite frequency, in `[0, 1]`: 1 keeps every
    /// mode undamped, smaller damps the modes the step cannot resolve.
    pub rho_inf: f64,
    /// The sampling interval of the output, a whole multiple of `step`.
    pub output_every: f64,
}

impl Settings {
    /// A step of `step` with light numerical damping (`rho_inf = 0.9`),
    /// output every `output_every`.
    #[must_use]
    pub fn new(step: f64, output_every: f64) -> Settings {
        Settings {
            step,
            rho_inf: 0.9,
            output_every,
        }
    }
}

/// A run's tip history.
#[derive(Clone, Debug, Default)]
pub struct Response {
    /// Output times, s (from 0).
    pub times: Vec<f64>,
    /// `tip_u1` at each output time, m.
    pub tip_u1: Vec<f64>,
    /// `tip_u2` at each output time, m.
    pub tip_u2: Vec<f64>,
    /// Time steps taken.
    pub steps: usize,
    /// Newton iterations (one factorization each).
    pub iterations: usize,
}

impl Response {
    /// `max_t |tip_u2|`.
    #[must_use]
    pub fn peak_u2(&self) -> f64 {
        self.tip_u2.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
}

/// `y += c a x` for `a` zero outside the band `|i - j| <= w`.
fn band_axpy(y: &mut DVector<f64>, c: f64, a: &DMatrix<f64>, w: usize, x: &DVector<f64>) {
    let n = y.len();
    for j in 0..n {
        let xj = c * x[j];
        if xj == 0.0 {
            continue;
        }
        for i in j.saturating_sub(w)..(j + w + 1).min(n) {
            y[i] += a[(i, j)] * xj;
        }
    }
}

/// `y += c a` inside the band `|i - j| <= w`.
fn band_add(y: &mut DMatrix<f64>, c: f64, a: &DMatrix<f64>, w: usize) {
    let n = y.nrows();
    for j in 0..n {
        for i in j.saturating_sub(w)..(j + w + 1).min(n) {
            y[(i, j)] += c * a[(i, j)];
        }
    }
}

/// The dynamic residual at one instant.
fn residual(
    model: &Model,
    b: &BaseState,
    q: &DVector<f64>,
    v: &DVector<f64>,
    acc: &DVector<f64>,
    force: &DVector<f64>,
) -> DVector<f64> {
    let (m, mj, w) = (model.mass(), model.mass_j(), model.half_band());
    let t = model.translation();
    let mut r = force.clone();
    band_axpy(&mut r, 1.0, m, w, acc);
    band_axpy(&mut r, 2.0 * b.w3, mj, w, v);
    band_axpy(&mut r, b.dw3, mj, w, q);
    band_axpy(&mut r, -b.w3 * b.w3, m, w, q);
    r += t.column(0) * b.acc[0] + t.column(1) * b.acc[1];
    r
}

/// Whole multiple `n` with `n * unit = span`, or an error naming `what`.
fn multiple(span: f64, unit: f64, what: &str) -> Result<usize, Error> {
    let n = (span / unit).round();
    if !(n >= 1.0 && (n * unit - span).abs() <= 1e-9 * span.abs().max(unit)) {
        return Err(Error::Input(format!(
            "{what} = {span} is not a whole multiple of the step {unit}"
        )));
    }
    Ok(n as usize)
}

/// Integrate from rest (straight, at rest in A) at `t = 0` to `t_end`.
///
/// # Errors
/// [`Error::Input`] for bad settings (a step that does not divide the
/// output interval or `t_end`, `rho_inf` outside `[0, 1]`, an invalid
/// motion); [`Error::Numerics`] when Newton fails to converge.
pub fn simulate(
    model: &Model,
    motion: &Motion,
    t_end: f64,
    s: &Settings,
) -> Result<Response, Error> {
    motion.check()?;
    if !(s.step.is_finite() && s.step > 0.0) {
        return Err(Error::Input(format!(
            "time step {} must be positive",
            s.step
        )));
    }
    if !(0.0..=1.0).contains(&s.rho_inf) {
        return Err(Error::Input(format!(
            "rho_inf = {} must lie in [0, 1]",
            s.rho_inf
        )));
    }
    let every = multiple(s.output_every, s.step, "output_every")?;
    let steps = multiple(t_end, s.step, "t_end")?;
    let h = s.step;
    let r = s.rho_inf;
    let am = (2.0 * r - 1.0) / (r + 1.0);
    let af = r / (r + 1.0);
    let gamma = 0.5 + af - am;
    let beta = 0.25 * (gamma + 0.5) * (gamma + 0.5);
    let c_acc = (1.0 - am) / ((1.0 - af) * beta * h * h);
    let c_vel = gamma / (beta * h);
    let tol = 1e-11 * model.beam().length;

    let mut q = model.straight();
    let n = q.len();
    let mut v = DVector::zeros(n);
    // The initial acceleration from the equations at t = 0.
    let el = model.elastic(&q);
    let r0 = residual(
        model,
        &motion.at(0.0),
        &q,
        &v,
        &DVector::zeros(n),
        &el.force,
    );
    let mut acc = -model
        .mass()
        .clone()
        .cholesky()
        .ok_or_else(|| Error::Numerics("mass matrix not positive definite".into()))?
        .solve(&r0);
    let mut a = acc.clone();

    let mut out = Response::default();
    let record = |t: f64, q: &DVector<f64>, out: &mut Response| {
        let [u1, u2] = model.tip_displacement(q);
        out.times.push(t);
        out.tip_u1.push(u1);
        out.tip_u2.push(u2);
    };
    record(0.0, &q, &mut out);
    for k in 1..=steps {
        let t = k as f64 * h;
        let b = motion.at(t);
        // Predictor: a_{n+1} = a_n.
        let q_base = &q + h * &v + (h * h * (0.5 - beta)) * &a;
        let mut qn = &q_base + (h * h * beta) * &a;
        // The step's rates from its end position (the scheme's update).
        let rates = |qn: &DVector<f64>| {
            let an = (qn - &q_base) / (h * h * beta);
            let vn = &v + (h * (1.0 - gamma)) * &a + (h * gamma) * &an;
            let accn = ((1.0 - am) * &an + am * &a - af * &acc) / (1.0 - af);
            (an, vn, accn)
        };
        let mut converged = false;
        for _ in 0..30 {
            let (_, vn, accn) = rates(&qn);
            let el = model.elastic(&qn);
            let res = residual(model, &b, &qn, &vn, &accn, &el.force);
            let mut jac = el.stiffness;
            let w = model.half_band();
            band_add(&mut jac, c_acc - b.w3 * b.w3, model.mass(), w);
            band_add(&mut jac, c_vel * 2.0 * b.w3 + b.dw3, model.mass_j(), w);
            let dq = crate::band::solve(&jac, model.half_band(), &res)
                .ok_or_else(|| Error::Numerics(format!("singular Newton matrix at t = {t}")))?;
            qn -= &dq;
            out.iterations += 1;
            if !dq.iter().all(|x| x.is_finite()) {
                return Err(Error::Numerics(format!(
                    "non-finite Newton update at t = {t}"
                )));
            }
            if dq.amax() <= tol {
                converged = true;
                break;
            }
        }
        if !converged {
            return Err(Error::Numerics(format!(
                "Newton did not converge in 30 iterations at t = {t}: use a smaller step"
            )));
        }
        let (an, vn, accn) = rates(&qn);
        q = qn;
        v = vn;
        a = an;
        acc = accn;
        out.steps += 1;
        if k % every == 0 {
            record(t, &q, &mut out);
        }
    }
    Ok(out)
}
