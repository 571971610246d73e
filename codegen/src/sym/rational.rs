//! Exact rational coefficients.
//!
//! Hand-written because the coefficients of a Kane derivation are small
//! (halves, twos) and a dependency such as `num-rational` would bring a
//! bignum stack the generator does not need; `i128` with overflow checks
//! covers every coefficient a beam derivation produces.

use std::cell::Cell;
use std::cmp::Ordering;
use std::fmt;
use std::ops::{Add, Mul, Neg, Sub};

/// A rational number in lowest terms with a positive denominator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Q {
    num: i128,
    den: i128,
}

thread_local! {
    static OVERFLOWED: Cell<bool> = const { Cell::new(false) };
}

/// Whether an exact coefficient overflowed `i128` since the last call, and
/// reset the flag. Arithmetic that overflows yields zero and sets the flag,
/// so the phase that started it can report a located error instead of
/// silently deriving wrong equations (or panicking).
#[must_use]
pub fn take_overflow() -> bool {
    OVERFLOWED.with(|c| c.replace(false))
}

fn overflowed() -> Q {
    OVERFLOWED.with(|c| c.set(true));
    Q::ZERO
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
        if num == i128::MIN || den == i128::MIN {
            return overflowed();
        }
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
        match (self.den / gcd(self.den, other.den)).checked_mul(other.den) {
            Some(d) => Q::new(n, d),
            None => overflowed(),
        }
    }

    /// Convert to the term table's rational.
    #[must_use]
    pub fn to_ir(self) -> kanegen_runtime::ir::Rational {
        match (i64::try_from(self.num), i64::try_from(self.den)) {
            (Ok(n), Ok(d)) => kanegen_runtime::ir::Rational::new(n, d),
            _ => {
                overflowed();
                kanegen_runtime::ir::Rational::ZERO
            }
        }
    }
}

impl Add for Q {
    type Output = Q;
    fn add(self, o: Q) -> Q {
        let g = gcd(self.den, o.den).max(1);
        let (a, b) = (self.den / g, o.den / g);
        let num = self
            .num
            .checked_mul(b)
            .zip(o.num.checked_mul(a))
            .and_then(|(x, y)| x.checked_add(y));
        match (num, self.den.checked_mul(b)) {
            (Some(n), Some(d)) => Q::new(n, d),
            _ => overflowed(),
        }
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
        // Cross-reduce first so that products stay as small as they can.
        let g1 = gcd(self.num, o.den).max(1);
        let g2 = gcd(o.num, self.den).max(1);
        match (
            (self.num / g1).checked_mul(o.num / g2),
            (self.den / g2).checked_mul(o.den / g1),
        ) {
            (Some(n), Some(d)) => Q::new(n, d),
            _ => overflowed(),
        }
    }
}

impl Neg for Q {
    type Output = Q;
    fn neg(self) -> Q {
        match self.num.checked_neg() {
            Some(num) => Q { num, den: self.den },
            None => overflowed(),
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
        match (
            self.num.checked_mul(other.den),
            other.num.checked_mul(self.den),
        ) {
            (Some(a), Some(b)) => a.cmp(&b),
            _ => self.to_f64().total_cmp(&other.to_f64()),
        }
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
