//! DOPRI5: Dormand-Prince 5(4) with 4th-order dense output, after Hairer's
//! `dopri5.f` (Hairer, Norsett & Wanner, Solving ODEs I, Sec. II.5 and
//! II.6). 7 stages, the last being `f(t + h, y1)` (FSAL), so 6 evaluations
//! per trial step and none for the dense output. See
//! [`super::dormand_prince`] for why this is not the `differential-equations`
//! crate's DOPRI5 (its dense output degrades to cubic Hermite).

use nalgebra::{DefaultAllocator, Dim, OVector, allocator::Allocator};

use super::dormand_prince::{
    Controller, Stiffness, dist2, first_step, h_max, rhs, trial_step, weight,
};
use super::{Kernel, SolveError, SolverOptions, Stats};
use crate::system::FirstOrderSystem;

/// Stages.
const S: usize = 7;

/// Nodes.
const C: [f64; 7] = [0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0, 1.0];
/// Coupling; the last row is the 5th-order weights (FSAL).
const A: [[f64; 7]; 7] = [
    [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0, 0.0],
    [
        19372.0 / 6561.0,
        -25360.0 / 2187.0,
        64448.0 / 6561.0,
        -212.0 / 729.0,
        0.0,
        0.0,
        0.0,
    ],
    [
        9017.0 / 3168.0,
        -355.0 / 33.0,
        46732.0 / 5247.0,
        49.0 / 176.0,
        -5103.0 / 18656.0,
        0.0,
        0.0,
    ],
    [
        35.0 / 384.0,
        0.0,
        500.0 / 1113.0,
        125.0 / 192.0,
        -2187.0 / 6784.0,
        11.0 / 84.0,
        0.0,
    ],
];
/// 5th-minus-4th-order error weights.
const E: [f64; 7] = [
    71.0 / 57600.0,
    0.0,
    -71.0 / 16695.0,
    71.0 / 1920.0,
    -17253.0 / 339200.0,
    22.0 / 525.0,
    -1.0 / 40.0,
];
/// Dense-output coefficients `d1..d7` (Shampine's 4th-order continuous extension).
const D: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

/// The DOPRI5 kernel. `k` holds the trial step's stages (`k[0] = f(t, y)`),
/// `acc` those of the last accepted step, swapped in on acceptance.
pub(crate) struct Dopri5<D: Dim>
where
    DefaultAllocator: Allocator<D>,
{
    rtol: f64,
    atol: f64,
    t: f64,
    y: OVector<f64, D>,
    /// Next trial step (from the controller).
    h: f64,
    t_prev: f64,
    y_prev: OVector<f64, D>,
    /// Size of the last accepted step.
    h_acc: f64,
    k: [OVector<f64, D>; S],
    acc: [OVector<f64, D>; S],
    y_new: OVector<f64, D>,
    y_stage: OVector<f64, D>,
    /// Hairer's `rcont`.
    cont: [OVector<f64, D>; 5],
    dense_ready: bool,
    accepted: usize,
    /// Evaluations made at setup beyond `f(t0, y0)` (the initial-step
    /// estimate), charged to the first step's [`Stats`].
    pending_evals: usize,
    ctrl: Controller,
    stiff: Stiffness,
}

impl<D: Dim> Dopri5<D>
where
    DefaultAllocator: Allocator<D>,
{
    pub(crate) fn new<Sys>(
        sys: &Sys,
        t0: f64,
        y0: &OVector<f64, D>,
        t_end: f64,
        options: &SolverOptions,
    ) -> Result<Self, SolveError>
    where
        Sys: FirstOrderSystem<Dim = D>,
        DefaultAllocator: Allocator<D, D>,
    {
        let z = || y0.clone();
        let mut k: [OVector<f64, D>; S] = std::array::from_fn(|_| z());
        rhs(sys, t0, y0, &mut k[0], 0)?;
        let h_max = h_max(options.h_max, t0, t_end);
        let (mut y1, mut f1) = (z(), z());
        let (h, pending_evals) =
            first_step(sys, t0, y0, &k[0], 5, options, h_max, &mut y1, &mut f1)?;
        Ok(Dopri5 {
            rtol: options.rtol,
            atol: options.atol,
            t: t0,
            y: z(),
            h,
            t_prev: t0,
            y_prev: z(),
            h_acc: 0.0,
            k,
            acc: std::array::from_fn(|_| z()),
            y_new: y1,
            y_stage: f1,
            cont: std::array::from_fn(|_| z()),
            dense_ready: false,
            accepted: 0,
            pending_evals,
            ctrl: Controller::new(5.0, 0.04, 0.2, 10.0, h_max),
            stiff: Stiffness::new(3.25),
        })
    }

    /// The interpolation coefficients of the last accepted step.
    fn prepare_dense(&mut self) {
        let h = self.h_acc;
        let (acc, c) = (&self.acc, &mut self.cont);
        for i in 0..self.y.len() {
            let ydiff = self.y[i] - self.y_prev[i];
            let bspl = h * acc[0][i] - ydiff;
            c[0][i] = self.y_prev[i];
            c[1][i] = ydiff;
            c[2][i] = bspl;
            c[3][i] = ydiff - h * acc[S - 1][i] - bspl;
            c[4][i] = h * (0..S).map(|j| D[j] * acc[j][i]).sum::<f64>();
        }
    }
}

impl<Sys> Kernel<Sys> for Dopri5<Sys::Dim>
where
    Sys: FirstOrderSystem,
    DefaultAllocator: Allocator<Sys::Dim> + Allocator<Sys::Dim, Sys::Dim>,
{
    fn step(&mut self, sys: &Sys, t_limit: f64, stats: &mut Stats) -> Result<bool, SolveError> {
        stats.rhs_evals += std::mem::take(&mut self.pending_evals);
        let steps = stats.steps;
        let (h, t_new) = trial_step(self.t, self.h, t_limit, steps)?;
        let n = self.y.len();
        {
            let Dopri5 {
                t,
                y,
                k,
                y_stage,
                y_new,
                ..
            } = self;
            // Stages 2..6 into y_stage (the last, at c = 1, is kept for the
            // stiffness test), then y1 into y_new and k[6] = f(t + h, y1).
            for i in 1..S {
                let (done, rest) = k.split_at_mut(i);
                let target = if i == S - 1 {
                    &mut *y_new
                } else {
                    &mut *y_stage
                };
                for c in 0..n {
                    let mut s = 0.0;
                    for (j, kj) in done.iter().enumerate() {
                        s += A[i][j] * kj[c];
                    }
                    target[c] = y[c] + h * s;
                }
                let ti = if i == S - 1 { t_new } else { *t + C[i] * h };
                stats.rhs_evals += 1;
                rhs(sys, ti, target, &mut rest[0], steps)?;
            }
        }
        let mut err = 0.0;
        for c in 0..n {
            let e: f64 = (0..S).map(|j| E[j] * self.k[j][c]).sum();
            err += (h * e / weight(self.rtol, self.atol, self.y[c], self.y_new[c])).powi(2);
        }
        let err = if n == 0 { 0.0 } else { (err / n as f64).sqrt() };
        let (accepted, h_next) = self.ctrl.next(h, err);
        self.h = h_next;
        if !accepted {
            return Ok(false);
        }
        self.accepted += 1;
        if self.stiff.due(self.accepted) {
            // h |lambda| from the last two stages (both at c = 1).
            let stnum = dist2(&self.k[S - 1], &self.k[S - 2]);
            let stden = dist2(&self.y_new, &self.y_stage);
            if self.stiff.test(h, stnum, stden) {
                return Err(SolveError::StiffnessDetected {
                    time: self.t,
                    steps,
                });
            }
        }
        std::mem::swap(&mut self.k, &mut self.acc);
        self.k[0].copy_from(&self.acc[S - 1]);
        std::mem::swap(&mut self.y_prev, &mut self.y);
        std::mem::swap(&mut self.y, &mut self.y_new);
        self.t_prev = self.t;
        self.t = t_new;
        self.h_acc = h;
        self.dense_ready = false;
        Ok(true)
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn t_prev(&self) -> f64 {
        self.t_prev
    }

    fn y(&self) -> &OVector<f64, Sys::Dim> {
        &self.y
    }

    fn interpolate(
        &mut self,
        _sys: &Sys,
        t: f64,
        out: &mut OVector<f64, Sys::Dim>,
        _stats: &mut Stats,
    ) -> Result<(), SolveError> {
        if self.accepted == 0 {
            out.copy_from(&self.y);
            return Ok(());
        }
        if !self.dense_ready {
            self.prepare_dense();
            self.dense_ready = true;
        }
        let s = (t - self.t_prev) / self.h_acc;
        let s1 = 1.0 - s;
        let c = &self.cont;
        for i in 0..out.len() {
            out[i] = c[0][i] + s * (c[1][i] + s1 * (c[2][i] + s * (c[3][i] + s1 * c[4][i])));
        }
        Ok(())
    }
}
