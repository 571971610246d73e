//! The traits that derived systems implement: generated fixed-size kernels
//! (`SVector<f64, N>` states) and the generic dynamic-size path
//! (`DVector<f64>` states) alike, so that every integrator serves both.

use nalgebra::{DefaultAllocator, Dim, OMatrix, OVector, allocator::Allocator};

/// A first-order system `y' = f(t, y)` with `y = [q; qdot]`, the form the
/// integrators take. The equations behind it are the linearized
/// `M qdd + G(t) qd + K(t) q = F(t)`.
pub trait FirstOrderSystem
where
    DefaultAllocator: Allocator<Self::Dim> + Allocator<Self::Dim, Self::Dim>,
{
    /// `Const<N>` for generated kernels, `Dyn` for the generic path.
    type Dim: Dim;

    /// The state dimension (twice the number of coordinates).
    fn dim(&self) -> Self::Dim;

    /// `dy = f(t, y)`, with no heap allocation for fixed-size states.
    fn rhs_inplace(&self, t: f64, y: &OVector<f64, Self::Dim>, dy: &mut OVector<f64, Self::Dim>);

    /// `jac = df/dy (t)` of a linear system, which does not depend on `y`:
    /// `[[0, I], [-M^-1 K(t), -M^-1 G(t)]]`. A nonlinear system (a
    /// higher-order model, a free rigid speed) writes its Jacobian at `y = 0`
    /// here and the true one in [`FirstOrderSystem::jacobian_at_inplace`].
    fn jacobian_inplace(&self, t: f64, jac: &mut OMatrix<f64, Self::Dim, Self::Dim>);

    /// `jac = df/dy (t, y)`: what implicit methods call. The default, right
    /// for every affine system, ignores `y`; a system whose
    /// [`FirstOrderSystem::is_affine`] is false must override it.
    fn jacobian_at_inplace(
        &self,
        t: f64,
        y: &OVector<f64, Self::Dim>,
        jac: &mut OMatrix<f64, Self::Dim, Self::Dim>,
    ) {
        let _ = y;
        self.jacobian_inplace(t, jac);
    }

    /// Whether `f` is independent of `t` (constant motion): the integrators may
    /// then precompute or propagate exactly.
    fn is_time_invariant(&self) -> bool {
        false
    }

    /// Whether `f` is affine in `y`, `f(t, y) = A(t) y + b(t)` with
    /// `A(t)` = [`FirstOrderSystem::jacobian_inplace`] and `b(t) = f(t, 0)`:
    /// true of every linearized model here. Exponential integrators
    /// (`integrate::Method::Magnus4`) integrate
    /// exactly this form and refuse a system that returns `false` (a later
    /// nonlinear model must).
    fn is_affine(&self) -> bool {
        true
    }

    /// An upper bound on the magnitude of the eigenvalues of the Jacobian at
    /// `t` (the fastest mode's frequency), for explicit stability checks.
    fn spectral_radius_bound(&self, t: f64) -> Option<f64> {
        let _ = t;
        None
    }
}

/// Physical outputs computed from a state (tip displacements), named.
pub trait Outputs
where
    DefaultAllocator: Allocator<Self::OutDim>,
{
    /// State dimension type.
    type OutDim: Dim;

    /// Names of the outputs, in the order [`Outputs::outputs_inplace`] writes them.
    fn output_names(&self) -> &[&'static str];

    /// Write the outputs for state `y` into `out` (length `output_names().len()`).
    fn outputs_inplace(&self, y: &OVector<f64, Self::OutDim>, out: &mut [f64]);
}
