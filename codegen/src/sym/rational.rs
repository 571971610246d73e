//! Exact rational coefficients.
//!
//! Hand-written because the coefficients of a Kane derivation are small
//! (halves, twos) and a dependency such as `num-rational` would bring a
//! bignum stack the generator does not need; `i128` with overflow checks
//! covers every coefficient a beam derivation produces.

use std::cmp::Ordering;
use std::fmt;
use std::ops::{Add, Mul, Neg, Sub};

/// A rational number in lowest terms with a positive denominator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Q {
    num: i128,
    den: i128,
}

fn gcd(mut a: i128, mut b: i128) -> i128 {
    a = a.abs();
    b = b.abs();
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a
}

impl Q {
    /// Zero.
    pub const ZERO: Q = Q { num: 0, den: 1 };
    /// One.
    pub const ONE: Q = Q { num: 1, den: 1 };

    /// `num/den` in lowest terms.
    ///
    /// # Panics
    /// Panics if `den == 0`: the engine never divides by a symbolic zero, so
    /// this is an internal invariant, not reachable from user input (the
    /// parser rejects division by a zero literal).
    #[must_use]
    pub fn new(num: i128, den: i128) -> Q {
        assert!(den != 0, "rational with zero denominator");
        let g = gcd(num, den).max(1);
        let s = if den < 0 { -1 } else { 1 };
        Q {
            num: s * num / g,
            den: s * den / g,
        }
    }

    /// An integer.
    #[must_use]
    pub fn int(n: i128) -> Q {
        Q { num: n, den: 1 }
    }

    /// Numerator.
    #[must_use]
    pub fn num(self) -> i128 {
        self.num
    }

    /// Denominator (positive).
    #[must_use]
    pub fn den(self) -> i128 {
        self.den
    }

    /// Whether zero.
    #[must_use]
    pub fn is_zero(self) -> bool {
        self.num == 0
    }

    /// Whether negative.
    #[must_use]
    pub fn is_negative(self) -> bool {
        self.num < 0
    }

    /// `1/self`.
    ///
    /// # Panics
    /// Panics on zero (internal invariant; see [`Q::new`]).
    #[must_use]
    pub fn recip(self) -> Q {
        Q::new(self.den, self.num)
    }

    /// Absolute value.
    #[must_use]
    pub fn abs(self) -> Q {
        Q {
            num: self.num.abs(),
            den: self.den,
        }
    }

    /// As `f64`.
    #[must_use]
    pub fn to_f64(self) -> f64 {
        self.num as f64 / self.den as f64
    }

    /// Greatest common divisor of two rationals (of numerators over the lcm
    /// of denominators), positive.
    #[must_use]
    pub fn gcd(self, other: Q) -> Q {
        if self.is_zero() {
            return other.abs();
        }
        if other.is_zero() {
            return self.abs();
        }
        let n = gcd(self.num, other.num);
        let d = self.den / gcd(self.den, other.den) * other.den;
        Q::new(n, d)
    }

    /// Convert to the term table's rational.
    #[must_use]
    pub fn to_ir(self) -> kanegen_runtime::ir::Rational {
        kanegen_runtime::ir::Rational::new(
            i64::try_from(self.num).unwrap_or(i64::MAX),
            i64::try_from(self.den).unwrap_or(i64::MAX),
        )
    }
}

impl Add for Q {
    type Output = Q;
    fn add(self, o: Q) -> Q {
        Q::new(self.num * o.den + o.num * self.den, self.den * o.den)
    }
}

impl Sub for Q {
    type Output = Q;
    fn sub(self, o: Q) -> Q {
        self + (-o)
    }
}

impl Mul for Q {
    type Output = Q;
    fn mul(self, o: Q) -> Q {
        Q::new(self.num * o.num, self.den * o.den)
    }
}

impl Neg for Q {
    type Output = Q;
    fn neg(self) -> Q {
        Q {
            num: -self.num,
            den: self.den,
        }
    }
}

impl PartialOrd for Q {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Q {
    fn cmp(&self, other: &Self) -> Ordering {
        (self.num * other.den).cmp(&(other.num * self.den))
    }
}

impl fmt::Display for Q {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.den == 1 {
            write!(f, "{}", self.num)
        } else {
            write!(f, "{}/{}", self.num, self.den)
        }
    }
}
