//! 3-vectors in the moving frame's basis `a1, a2, a3`.

use super::expr::Expr;

/// A vector `c0 a1 + c1 a2 + c2 a3` with symbolic components.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Vector(pub [Expr; 3]);

impl Vector {
    /// The zero vector.
    #[must_use]
    pub fn zero() -> Vector {
        Vector::default()
    }

    /// Basis vector `k` (0, 1, 2).
    #[must_use]
    pub fn basis(k: usize) -> Vector {
        let mut v = Vector::zero();
        v.0[k] = Expr::one();
        v
    }

    fn map(&self, f: impl Fn(&Expr) -> Expr) -> Vector {
        Vector([f(&self.0[0]), f(&self.0[1]), f(&self.0[2])])
    }

    /// Sum.
    #[must_use]
    pub fn add(&self, o: &Vector) -> Vector {
        Vector([
            self.0[0].add(&o.0[0]),
            self.0[1].add(&o.0[1]),
            self.0[2].add(&o.0[2]),
        ])
    }

    /// Difference.
    #[must_use]
    pub fn sub(&self, o: &Vector) -> Vector {
        self.add(&o.neg())
    }

    /// Negation.
    #[must_use]
    pub fn neg(&self) -> Vector {
        self.map(Expr::neg)
    }

    /// Scalar times vector.
    #[must_use]
    pub fn scale(&self, s: &Expr) -> Vector {
        self.map(|c| s.mul(c))
    }

    /// Dot product (the basis is orthonormal).
    #[must_use]
    pub fn dot(&self, o: &Vector) -> Expr {
        self.0[0]
            .mul(&o.0[0])
            .add(&self.0[1].mul(&o.0[1]))
            .add(&self.0[2].mul(&o.0[2]))
    }

    /// Cross product in the right-handed basis.
    #[must_use]
    pub fn cross(&self, o: &Vector) -> Vector {
        let [a0, a1, a2] = &self.0;
        let [b0, b1, b2] = &o.0;
        Vector([
            a1.mul(b2).sub(&a2.mul(b1)),
            a2.mul(b0).sub(&a0.mul(b2)),
            a0.mul(b1).sub(&a1.mul(b0)),
        ])
    }

    /// Time derivative in the moving frame A (the basis is fixed in A).
    #[must_use]
    pub fn d_time_a(&self) -> Vector {
        self.map(Expr::d_time)
    }

    /// Time derivative in the inertial frame N: `dA(v)/dt + w x v`.
    #[must_use]
    pub fn d_time_n(&self, w: &Vector) -> Vector {
        self.d_time_a().add(&w.cross(self))
    }

    /// Partial derivative by `q_{field,i}` differentiated `order` times.
    #[must_use]
    pub fn d_coord(&self, field: u16, order: u8) -> Vector {
        self.map(|c| c.d_coord(field, order))
    }

    /// Partial derivative by the motion signal `k` differentiated `d` times.
    #[must_use]
    pub fn d_signal(&self, k: u8, d: u8) -> Vector {
        self.map(|c| c.d_signal(k, d))
    }

    /// Partial derivative by spatial variable `v`.
    #[must_use]
    pub fn d_var(&self, v: u8) -> Vector {
        self.map(|c| c.d_var(v))
    }

    /// Keep coordinate orders `<= max`.
    #[must_use]
    pub fn truncate(&self, max: u32) -> Vector {
        self.map(|c| c.truncate(max))
    }

    /// Whether all components are zero.
    #[must_use]
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(Expr::is_zero)
    }
}
