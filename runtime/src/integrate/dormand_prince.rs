//! Dormand-Prince 5(4) and 8(5,3) from `differential-equations` 0.7.0
//! (pinned), behind the crate's [`Kernel`] trait: only this file knows that
//! crate's API.

use std::cell::Cell;

use differential_equations::error::Error as DeError;
use differential_equations::interpolate::Interpolation;
use differential_equations::methods::{DormandPrince as DpFamily, ExplicitRungeKutta, Ordinary};
use differential_equations::ode::{ODE, OrdinaryNumericalMethod};
use nalgebra::{DefaultAllocator, OVector, allocator::Allocator};

use super::{Kernel, SolveError, SolverOptions, Stats};
use crate::system::FirstOrderSystem;

type Dp5<D> = ExplicitRungeKutta<Ordinary, DpFamily, f64, OVector<f64, D>, 5, 7, 7>;
type Dp8<D> = ExplicitRungeKutta<Ordinary, DpFamily, f64, OVector<f64, D>, 8, 12, 16>;

/// The system seen as the backend's `ODE`. Records the first time the system
/// returned a non-finite rate for a finite state (a fault of the system, not a
/// too-large trial step, which the controller handles).
struct Adapter<'s, S> {
    sys: &'s S,
    fault: Cell<Option<f64>>,
}

impl<S: FirstOrderSystem> ODE<f64, OVector<f64, S::Dim>> for Adapter<'_, S>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn diff(&self, t: f64, y: &OVector<f64, S::Dim>, dydt: &mut OVector<f64, S::Dim>) {
        self.sys.rhs_inplace(t, y, dydt);
        if self.fault.get().is_none()
            && dydt.iter().any(|v| !v.is_finite())
            && y.iter().all(|v| v.is_finite())
        {
            self.fault.set(Some(t));
        }
    }
}

pub(crate) struct DormandPrince<M> {
    method: M,
}

fn map_error<Y: differential_equations::traits::State<f64>>(
    e: DeError<f64, Y>,
    h: f64,
    steps: usize,
) -> SolveError {
    match e {
        DeError::StepSize { t, .. } => SolveError::StepUnderflow { time: t, step: h },
        DeError::MaxSteps { t, .. } => SolveError::MaxSteps { time: t, steps },
        DeError::Stiffness { t, .. } => SolveError::StiffnessDetected { time: t, steps },
        DeError::BadInput { msg } => SolveError::InvalidInput { reason: msg },
        DeError::LinearAlgebra { t, msg, .. } => SolveError::Backend {
            time: t,
            message: msg,
        },
        DeError::OutOfBounds {
            t_interp,
            t_prev,
            t_curr,
        } => SolveError::InvalidInput {
            reason: format!(
                "interpolation time {t_interp} is outside the last step [{t_prev}, {t_curr}]"
            ),
        },
        _ => SolveError::Backend {
            time: f64::NAN,
            message: "unexpected error from differential-equations".into(),
        },
    }
}

macro_rules! constructor {
    ($name:ident, $ty:ident, $wrap:ident) => {
        pub(crate) fn $name<S>(
            sys: &S,
            t0: f64,
            y0: &OVector<f64, S::Dim>,
            t_end: f64,
            options: &SolverOptions,
        ) -> Result<Self, SolveError>
        where
            S: FirstOrderSystem<Dim = D>,
            DefaultAllocator: Allocator<D, D>,
        {
            let mut m = $ty::<S::Dim>::$name()
                .rtol(options.rtol)
                .atol(options.atol)
                // Step budget and its error are the Stepper's.
                .max_steps(usize::MAX);
            if let Some(h0) = options.h0 {
                m = m.h0(h0);
            }
            if let Some(h_max) = options.h_max {
                m = m.h_max(h_max);
            }
            let mut method = $wrap(m);
            let ode = Adapter {
                sys,
                fault: Cell::new(None),
            };
            method
                .init(&ode, t0, t_end, y0)
                .map_err(|e| map_error(e, 0.0, 0))?;
            if let Some(time) = ode.fault.get() {
                return Err(SolveError::NonFinite { time, steps: 0 });
            }
            Ok(DormandPrince { method })
        }
    };
}

/// Identity wrappers, so one generic kernel serves both tableaux.
pub(crate) struct Dp5Wrap<D: nalgebra::Dim>(Dp5<D>)
where
    DefaultAllocator: Allocator<D>;
/// See [`Dp5Wrap`].
pub(crate) struct Dp8Wrap<D: nalgebra::Dim>(Dp8<D>)
where
    DefaultAllocator: Allocator<D>;

macro_rules! delegate {
    ($w:ident) => {
        impl<D: nalgebra::Dim> OrdinaryNumericalMethod<f64, OVector<f64, D>> for $w<D>
        where
            DefaultAllocator: Allocator<D>,
        {
            fn init<F>(
                &mut self,
                ode: &F,
                t0: f64,
                tf: f64,
                y0: &OVector<f64, D>,
            ) -> Result<differential_equations::stats::Evals, DeError<f64, OVector<f64, D>>>
            where
                F: ODE<f64, OVector<f64, D>> + ?Sized,
            {
                self.0.init(ode, t0, tf, y0)
            }
            fn step<F>(
                &mut self,
                ode: &F,
            ) -> Result<differential_equations::stats::Evals, DeError<f64, OVector<f64, D>>>
            where
                F: ODE<f64, OVector<f64, D>> + ?Sized,
            {
                self.0.step(ode)
            }
            fn t(&self) -> f64 {
                self.0.t()
            }
            fn y(&self) -> &OVector<f64, D> {
                self.0.y()
            }
            fn t_prev(&self) -> f64 {
                self.0.t_prev()
            }
            fn y_prev(&self) -> &OVector<f64, D> {
                self.0.y_prev()
            }
            fn h(&self) -> f64 {
                self.0.h()
            }
            fn set_h(&mut self, h: f64) {
                self.0.set_h(h)
            }
            fn status(&self) -> &differential_equations::status::Status<f64, OVector<f64, D>> {
                self.0.status()
            }
            fn set_status(
                &mut self,
                status: differential_equations::status::Status<f64, OVector<f64, D>>,
            ) {
                self.0.set_status(status)
            }
        }

        impl<D: nalgebra::Dim> Interpolation<f64, OVector<f64, D>> for $w<D>
        where
            DefaultAllocator: Allocator<D>,
        {
            fn interpolate(
                &mut self,
                t: f64,
            ) -> Result<OVector<f64, D>, DeError<f64, OVector<f64, D>>> {
                self.0.interpolate(t)
            }
        }
    };
}

delegate!(Dp5Wrap);
delegate!(Dp8Wrap);

impl<D: nalgebra::Dim> DormandPrince<Dp5Wrap<D>>
where
    DefaultAllocator: Allocator<D>,
{
    constructor!(dopri5, Dp5, Dp5Wrap);
}

impl<D: nalgebra::Dim> DormandPrince<Dp8Wrap<D>>
where
    DefaultAllocator: Allocator<D>,
{
    constructor!(dop853, Dp8, Dp8Wrap);
}

impl<S, M> Kernel<S> for DormandPrince<M>
where
    S: FirstOrderSystem,
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
    M: OrdinaryNumericalMethod<f64, OVector<f64, S::Dim>>
        + Interpolation<f64, OVector<f64, S::Dim>>,
{
    fn step(&mut self, sys: &S, t_limit: f64, stats: &mut Stats) -> Result<bool, SolveError> {
        let t = self.method.t();
        let h = self.method.h();
        if t + h > t_limit {
            self.method.set_h(t_limit - t);
        }
        let ode = Adapter {
            sys,
            fault: Cell::new(None),
        };
        let h = self.method.h();
        let evals = self
            .method
            .step(&ode)
            .map_err(|e| map_error(e, h, stats.steps))?;
        stats.rhs_evals += evals.function;
        if let Some(time) = ode.fault.get() {
            return Err(SolveError::NonFinite {
                time,
                steps: stats.steps,
            });
        }
        if !self.method.h().is_finite() {
            return Err(SolveError::NonFinite {
                time: self.method.t(),
                steps: stats.steps,
            });
        }
        Ok(self.method.t() != t)
    }

    fn t(&self) -> f64 {
        self.method.t()
    }

    fn t_prev(&self) -> f64 {
        self.method.t_prev()
    }

    fn y(&self) -> &OVector<f64, S::Dim> {
        self.method.y()
    }

    fn interpolate(
        &mut self,
        _sys: &S,
        t: f64,
        out: &mut OVector<f64, S::Dim>,
        _stats: &mut Stats,
    ) -> Result<(), SolveError> {
        let y = self
            .method
            .interpolate(t)
            .map_err(|e| map_error(e, 0.0, 0))?;
        out.copy_from(&y);
        Ok(())
    }
}
