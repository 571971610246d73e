//! Classical fixed-step 4th-order Runge-Kutta, with a stability check and
//! cubic Hermite dense output (`f` at both ends of a step is at hand: the
//! end slope is the next step's first stage).

use nalgebra::{DefaultAllocator, OVector, allocator::Allocator};

use super::{Kernel, SolveError, Stats, hermite};
use crate::system::FirstOrderSystem;

/// RK4 on the real axis is stable for `h |lambda| <= 2.785`; on the imaginary
/// axis (undamped oscillation) the limit is `2 sqrt 2 = 2.828`, so `2.785`
/// bounds both.
pub(crate) const RK4_STABILITY: f64 = 2.785;

pub(crate) struct Rk4<D: nalgebra::Dim>
where
    DefaultAllocator: Allocator<D>,
{
    step: f64,
    t: f64,
    t_prev: f64,
    y: OVector<f64, D>,
    y_prev: OVector<f64, D>,
    f: OVector<f64, D>,
    f_prev: OVector<f64, D>,
    k2: OVector<f64, D>,
    k3: OVector<f64, D>,
    k4: OVector<f64, D>,
    tmp: OVector<f64, D>,
}

impl<D: nalgebra::Dim> Rk4<D>
where
    DefaultAllocator: Allocator<D>,
{
    pub(crate) fn new<S>(sys: &S, t0: f64, y0: &OVector<f64, D>, step: f64) -> Self
    where
        S: FirstOrderSystem<Dim = D>,
        DefaultAllocator: Allocator<D, D>,
    {
        let mut f = y0.clone();
        sys.rhs_inplace(t0, y0, &mut f);
        Rk4 {
            step,
            t: t0,
            t_prev: t0,
            y: y0.clone(),
            y_prev: y0.clone(),
            f_prev: f.clone(),
            k2: f.clone(),
            k3: f.clone(),
            k4: f.clone(),
            tmp: f.clone(),
            f,
        }
    }
}

impl<S: FirstOrderSystem> Kernel<S> for Rk4<S::Dim>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn step(&mut self, sys: &S, t_limit: f64, stats: &mut Stats) -> Result<bool, SolveError> {
        if let Some(rho) = sys.spectral_radius_bound(self.t)
            && rho > 0.0
            && self.step * rho > RK4_STABILITY
        {
            return Err(SolveError::ExplicitStabilityLimit {
                time: self.t,
                step: self.step,
                limit: RK4_STABILITY / rho,
            });
        }
        let remaining = t_limit - self.t;
        // Land on the end time; never leave a sliver of a last step.
        let h = if remaining <= self.step * (1.0 + 1e-9) {
            remaining
        } else {
            self.step
        };
        let t = self.t;
        let n = self.y.len();
        for i in 0..n {
            self.tmp[i] = self.y[i] + 0.5 * h * self.f[i];
        }
        sys.rhs_inplace(t + 0.5 * h, &self.tmp, &mut self.k2);
        for i in 0..n {
            self.tmp[i] = self.y[i] + 0.5 * h * self.k2[i];
        }
        sys.rhs_inplace(t + 0.5 * h, &self.tmp, &mut self.k3);
        for i in 0..n {
            self.tmp[i] = self.y[i] + h * self.k3[i];
        }
        sys.rhs_inplace(t + h, &self.tmp, &mut self.k4);
        self.y_prev.copy_from(&self.y);
        self.f_prev.copy_from(&self.f);
        for i in 0..n {
            self.y[i] += h / 6.0 * (self.f[i] + 2.0 * self.k2[i] + 2.0 * self.k3[i] + self.k4[i]);
        }
        self.t_prev = t;
        self.t = if remaining <= self.step * (1.0 + 1e-9) {
            t_limit
        } else {
            t + h
        };
        sys.rhs_inplace(self.t, &self.y, &mut self.f);
        stats.rhs_evals += 4;
        if self.f.iter().any(|v| !v.is_finite()) && self.y.iter().all(|v| v.is_finite()) {
            return Err(SolveError::NonFinite {
                time: self.t,
                steps: stats.steps,
            });
        }
        Ok(true)
    }

    fn t(&self) -> f64 {
        self.t
    }

    fn t_prev(&self) -> f64 {
        self.t_prev
    }

    fn y(&self) -> &OVector<f64, S::Dim> {
        &self.y
    }

    fn interpolate(
        &mut self,
        _sys: &S,
        t: f64,
        out: &mut OVector<f64, S::Dim>,
        _stats: &mut Stats,
    ) -> Result<(), SolveError> {
        hermite(
            self.t_prev,
            &self.y_prev,
            &self.f_prev,
            self.t,
            &self.y,
            &self.f,
            t,
            out,
        );
        Ok(())
    }
}
