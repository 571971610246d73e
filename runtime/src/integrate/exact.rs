//! The exact propagator of a time-invariant affine system `y' = A y + b`:
//! `y(t + h) = Phi(h) y(t) + g(h)`, read off the matrix exponential of the
//! augmented matrix `h [[A, b], [0, 0]]` (nalgebra's Pade scaling-and-squaring
//! `exp`). `Phi` and `g` are recomputed only when `h` changes; applying them
//! does not allocate.

use nalgebra::{DMatrix, DefaultAllocator, OMatrix, OVector, allocator::Allocator};

use super::{Kernel, SolveError, Stats};
use crate::system::FirstOrderSystem;

pub(crate) struct Exact<D: nalgebra::Dim>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    step: Option<f64>,
    t: f64,
    t_prev: f64,
    y: OVector<f64, D>,
    y_prev: OVector<f64, D>,
    /// Augmented generator `[[A, b], [0, 0]]`.
    aug: DMatrix<f64>,
    phi: OMatrix<f64, D, D>,
    g: OVector<f64, D>,
    phi_h: Option<f64>,
}

impl<D: nalgebra::Dim> Exact<D>
where
    DefaultAllocator: Allocator<D> + Allocator<D, D>,
{
    pub(crate) fn new<S>(sys: &S, t0: f64, y0: &OVector<f64, D>, step: Option<f64>) -> Self
    where
        S: FirstOrderSystem<Dim = D>,
    {
        let dim = sys.dim();
        let n = y0.len();
        let mut jac = OMatrix::<f64, D, D>::zeros_generic(dim, dim);
        sys.jacobian_inplace(t0, &mut jac);
        let zero = OVector::<f64, D>::zeros_generic(dim, nalgebra::U1);
        let mut b = zero.clone();
        sys.rhs_inplace(t0, &zero, &mut b);
        let mut aug = DMatrix::<f64>::zeros(n + 1, n + 1);
        for i in 0..n {
            for j in 0..n {
                aug[(i, j)] = jac[(i, j)];
            }
            aug[(i, n)] = b[i];
        }
        Exact {
            step,
            t: t0,
            t_prev: t0,
            y: y0.clone(),
            y_prev: y0.clone(),
            aug,
            phi: jac,
            g: b,
            phi_h: None,
        }
    }

    /// `(Phi(h), g(h))` into `phi`, `g`.
    fn propagator(&self, h: f64, phi: &mut OMatrix<f64, D, D>, g: &mut OVector<f64, D>) {
        let n = self.y.len();
        let e = expm(&(&self.aug * h));
        for i in 0..n {
            for j in 0..n {
                phi[(i, j)] = e[(i, j)];
            }
            g[i] = e[(i, n)];
        }
    }
}

impl<S: FirstOrderSystem> Kernel<S> for Exact<S::Dim>
where
    DefaultAllocator: Allocator<S::Dim> + Allocator<S::Dim, S::Dim>,
{
    fn step(&mut self, _sys: &S, t_limit: f64, stats: &mut Stats) -> Result<bool, SolveError> {
        let remaining = t_limit - self.t;
        let h = match self.step {
            Some(s) if s < remaining * (1.0 - 1e-12) => s,
            _ => remaining,
        };
        if self.phi_h != Some(h) {
            let (mut phi, mut g) = (self.phi.clone(), self.g.clone());
            self.propagator(h, &mut phi, &mut g);
            self.phi = phi;
            self.g = g;
            self.phi_h = Some(h);
            stats.factorizations += 1;
        }
        self.y_prev.copy_from(&self.y);
        self.y.gemv(1.0, &self.phi, &self.y_prev, 0.0);
        self.y += &self.g;
        self.t_prev = self.t;
        self.t = if h == remaining { t_limit } else { self.t + h };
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
        stats: &mut Stats,
    ) -> Result<(), SolveError> {
        let (mut phi, mut g) = (self.phi.clone(), self.g.clone());
        self.propagator(t - self.t_prev, &mut phi, &mut g);
        stats.factorizations += 1;
        out.gemv(1.0, &phi, &self.y_prev, 0.0);
        *out += &g;
        Ok(())
    }
}

/// Outside any generic context: in one, the `Allocator` where-clauses in scope
/// hide nalgebra's impls for `Dyn` from trait selection.
fn expm(m: &DMatrix<f64>) -> DMatrix<f64> {
    m.exp()
}
