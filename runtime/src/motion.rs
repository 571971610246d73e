//! The prescribed rigid-body motion as the equations see it: six signals
//! (`w1 w2 w3 v1 v2 v3`, in the frame's basis) and their first time
//! derivatives at one instant.

/// Values of the six motion signals and their rates at one instant:
/// `values[k] = [signal_k(t), d signal_k / dt (t)]`, `k` in the order
/// `w1 w2 w3 v1 v2 v3`. This is the layout [`crate::ir::MotionPoly::eval`]
/// takes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MotionState {
    /// `[value, rate]` per signal.
    pub values: [[f64; 2]; 6],
}

/// Anything that can say what the prescribed motion is at time `t`.
///
/// Generated kernels are generic over this trait, so a user's own motion (a
/// closure, a controller's set point) is called without dynamic dispatch.
pub trait MotionSource {
    /// The six signals and their rates at `t`.
    fn at(&self, t: f64) -> MotionState;
}

impl<F> MotionSource for F
where
    F: Fn(f64) -> MotionState,
{
    fn at(&self, t: f64) -> MotionState {
        self(t)
    }
}
