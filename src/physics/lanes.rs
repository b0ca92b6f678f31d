//! `Lanes<N>`: a lean first-order dual number with `N` derivative directions stored inline,
//! `re + sum_k eps[k] e_k`, implementing num-dual's `DualNum<Primitive = f64>` so that it
//! is a [`Real`](super::real::Real) and goes through every generic physics and map routine.
//!
//! Why our own type: num-dual's `DualSVec64<N>` keeps its derivative as
//! `Option<SVector<f64, N>>`. Every operation branches on the option pair and goes through
//! nalgebra's generic matrix arithmetic, and on a chained inspiral it costs about 6x the f64
//! chain for N = 4..6 (measured: the adjoint's 6-lane sweep 5.9-8.5x, the free-rate fit's
//! 4-direction Jacobian 5.2x), where the arithmetic itself asks for about 1 + N/2 (a
//! product is 1 + 2N flops against 1, a transcendental 1 + N multiplies beside the expensive
//! primal). Here the lanes are a plain `[f64; N]`: no branch, fixed-length loops the
//! compiler unrolls and vectorises. The derivative rules are num-dual's own first-order
//! rules (`impl_derivatives.rs`), written out once for one level (`InnerDual = f64`); the
//! tests check every rule against central differences and the whole chained inspiral's
//! Jacobian against `DualSVec64` to round-off.
//!
//! `Rem` keeps the derivative of the dividend (the remainder's derivative almost
//! everywhere), where num-dual leaves it unimplemented.

use num_dual::{DualNum, DualStruct, Mappable};
use num_traits::{FromPrimitive, Inv, Num, One, Signed, Zero};
use std::fmt;
use std::iter::{Product, Sum};
use std::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

/// A first-order dual number with `N` derivative lanes.
#[derive(Clone, Copy, Debug)]
pub struct Lanes<const N: usize> {
    /// Real part.
    pub re: f64,
    /// Derivative lanes.
    pub eps: [f64; N],
}

impl<const N: usize> Lanes<N> {
    /// From its parts.
    #[inline(always)]
    pub fn new(re: f64, eps: [f64; N]) -> Self {
        Self { re, eps }
    }

    /// A constant (all lanes zero).
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Self { re, eps: [0.0; N] }
    }

    /// Seed lane `k` with 1 (the independent variable `k`).
    #[inline(always)]
    pub fn derivative(mut self, k: usize) -> Self {
        self.eps = [0.0; N];
        self.eps[k] = 1.0;
        self
    }

    /// `f(re) + f'(re) eps`.
    #[inline(always)]
    fn chain(&self, f0: f64, f1: f64) -> Self {
        let mut eps = self.eps;
        for e in eps.iter_mut() {
            *e *= f1;
        }
        Self { re: f0, eps }
    }
}

impl<const N: usize> From<f64> for Lanes<N> {
    #[inline(always)]
    fn from(x: f64) -> Self {
        Self::constant(x)
    }
}

// ---- arithmetic between duals

impl<const N: usize> Add for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self.re += o.re;
        for k in 0..N {
            self.eps[k] += o.eps[k];
        }
        self
    }
}

impl<const N: usize> Sub for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: Self) -> Self {
        self.re -= o.re;
        for k in 0..N {
            self.eps[k] -= o.eps[k];
        }
        self
    }
}

impl<const N: usize> Mul for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut eps = [0.0; N];
        for k in 0..N {
            eps[k] = self.eps[k] * o.re + o.eps[k] * self.re;
        }
        Self {
            re: self.re * o.re,
            eps,
        }
    }
}

impl<const N: usize> Div for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = o.re.recip();
        let re = self.re * inv;
        let mut eps = [0.0; N];
        for k in 0..N {
            eps[k] = (self.eps[k] * o.re - o.eps[k] * self.re) * inv * inv;
        }
        Self { re, eps }
    }
}

impl<const N: usize> Rem for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn rem(self, o: Self) -> Self {
        // x - n y with n = trunc(x / y) locally constant
        let n = (self.re / o.re).trunc();
        let mut eps = self.eps;
        for k in 0..N {
            eps[k] -= n * o.eps[k];
        }
        Self {
            re: self.re % o.re,
            eps,
        }
    }
}

macro_rules! by_ref {
    ($($trt:ident $mth:ident),*) => {$(
        impl<'a, const N: usize> $trt<&'a Lanes<N>> for Lanes<N> {
            type Output = Lanes<N>;
            #[inline(always)]
            fn $mth(self, o: &'a Lanes<N>) -> Lanes<N> {
                $trt::$mth(self, *o)
            }
        }
        impl<'a, const N: usize> $trt<Lanes<N>> for &'a Lanes<N> {
            type Output = Lanes<N>;
            #[inline(always)]
            fn $mth(self, o: Lanes<N>) -> Lanes<N> {
                $trt::$mth(*self, o)
            }
        }
        impl<'a, 'b, const N: usize> $trt<&'b Lanes<N>> for &'a Lanes<N> {
            type Output = Lanes<N>;
            #[inline(always)]
            fn $mth(self, o: &'b Lanes<N>) -> Lanes<N> {
                $trt::$mth(*self, *o)
            }
        }
        impl<'a, const N: usize> $trt<f64> for &'a Lanes<N> {
            type Output = Lanes<N>;
            #[inline(always)]
            fn $mth(self, o: f64) -> Lanes<N> {
                $trt::$mth(*self, o)
            }
        }
    )*};
}
by_ref!(Add add, Sub sub, Mul mul, Div div, Rem rem);

// ---- arithmetic with f64

impl<const N: usize> Add<f64> for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: f64) -> Self {
        self.re += o;
        self
    }
}

impl<const N: usize> Sub<f64> for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: f64) -> Self {
        self.re -= o;
        self
    }
}

impl<const N: usize> Mul<f64> for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(mut self, o: f64) -> Self {
        self.re *= o;
        for e in self.eps.iter_mut() {
            *e *= o;
        }
        self
    }
}

impl<const N: usize> Div<f64> for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: f64) -> Self {
        // a division of the real part and a product for the lanes: the real part stays
        // bit-identical to the f64 computation
        let inv = o.recip();
        let mut eps = self.eps;
        for e in eps.iter_mut() {
            *e *= inv;
        }
        Self {
            re: self.re / o,
            eps,
        }
    }
}

impl<const N: usize> Rem<f64> for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn rem(mut self, o: f64) -> Self {
        self.re %= o;
        self
    }
}

impl<const N: usize> Neg for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(mut self) -> Self {
        self.re = -self.re;
        for e in self.eps.iter_mut() {
            *e = -*e;
        }
        self
    }
}

impl<const N: usize> Neg for &Lanes<N> {
    type Output = Lanes<N>;
    #[inline(always)]
    fn neg(self) -> Lanes<N> {
        -*self
    }
}

macro_rules! assign {
    ($($trt:ident $mth:ident $op:ident),*) => {$(
        impl<const N: usize> $trt for Lanes<N> {
            #[inline(always)]
            fn $mth(&mut self, o: Self) {
                *self = (*self).$op(o);
            }
        }
        impl<const N: usize> $trt<f64> for Lanes<N> {
            #[inline(always)]
            fn $mth(&mut self, o: f64) {
                *self = (*self).$op(o);
            }
        }
    )*};
}
assign!(
    AddAssign add_assign add,
    SubAssign sub_assign sub,
    MulAssign mul_assign mul,
    DivAssign div_assign div,
    RemAssign rem_assign rem
);

// ---- num-traits

impl<const N: usize> Zero for Lanes<N> {
    #[inline(always)]
    fn zero() -> Self {
        Self::constant(0.0)
    }
    #[inline(always)]
    fn is_zero(&self) -> bool {
        self.re == 0.0
    }
}

impl<const N: usize> One for Lanes<N> {
    #[inline(always)]
    fn one() -> Self {
        Self::constant(1.0)
    }
    #[inline(always)]
    fn is_one(&self) -> bool {
        self.re == 1.0
    }
}

impl<const N: usize> Num for Lanes<N> {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, <f64 as Num>::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::constant)
    }
}

impl<const N: usize> Signed for Lanes<N> {
    #[inline(always)]
    fn abs(&self) -> Self {
        if self.re.is_sign_positive() {
            *self
        } else {
            -*self
        }
    }
    fn abs_sub(&self, other: &Self) -> Self {
        if self.re > other.re {
            *self - *other
        } else {
            Self::zero()
        }
    }
    fn signum(&self) -> Self {
        if self.re > 0.0 {
            Self::one()
        } else if self.re == 0.0 {
            Self::zero()
        } else {
            -Self::one()
        }
    }
    fn is_positive(&self) -> bool {
        self.re.is_sign_positive()
    }
    fn is_negative(&self) -> bool {
        self.re.is_sign_negative()
    }
}

impl<const N: usize> Inv for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn inv(self) -> Self {
        self.recip()
    }
}

impl<const N: usize> Sum for Lanes<N> {
    fn sum<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + b)
    }
}

impl<'a, const N: usize> Sum<&'a Lanes<N>> for Lanes<N> {
    fn sum<I: Iterator<Item = &'a Lanes<N>>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + *b)
    }
}

impl<const N: usize> Product for Lanes<N> {
    fn product<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * b)
    }
}

impl<'a, const N: usize> Product<&'a Lanes<N>> for Lanes<N> {
    fn product<I: Iterator<Item = &'a Lanes<N>>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * *b)
    }
}

impl<const N: usize> FromPrimitive for Lanes<N> {
    fn from_i64(n: i64) -> Option<Self> {
        f64::from_i64(n).map(Self::constant)
    }
    fn from_u64(n: u64) -> Option<Self> {
        f64::from_u64(n).map(Self::constant)
    }
    fn from_f64(n: f64) -> Option<Self> {
        Some(Self::constant(n))
    }
}

// ---- comparisons (by the real part, as num-dual)

impl<const N: usize> PartialEq for Lanes<N> {
    #[inline(always)]
    fn eq(&self, o: &Self) -> bool {
        self.re == o.re
    }
}

impl<const N: usize> PartialEq<f64> for Lanes<N> {
    #[inline(always)]
    fn eq(&self, o: &f64) -> bool {
        self.re == *o
    }
}

impl<const N: usize> PartialOrd for Lanes<N> {
    #[inline(always)]
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(&o.re)
    }
}

impl<const N: usize> PartialOrd<f64> for Lanes<N> {
    #[inline(always)]
    fn partial_cmp(&self, o: &f64) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(o)
    }
}

impl<const N: usize> fmt::Display for Lanes<N> {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{}", self.re)?;
        for (k, e) in self.eps.iter().enumerate() {
            write!(f, " + {e}ε{k}")?;
        }
        Ok(())
    }
}

// ---- num-dual

impl<const N: usize> DualStruct for Lanes<N> {
    type Real = f64;
    type Inner = f64;
    #[inline(always)]
    fn re(&self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn from_inner(inner: &f64) -> Self {
        Self::constant(*inner)
    }
}

impl<const N: usize> Mappable<Self> for Lanes<N> {
    type Output<O> = O;
    #[inline]
    fn map_dual<G: Fn(Self) -> O, O>(self, g: G) -> O {
        g(self)
    }
}

impl<const N: usize> DualNum for Lanes<N> {
    type Primitive = f64;
    const NDERIV: usize = 1;
    type InnerDual = f64;

    #[inline(always)]
    fn from_re(re: f64) -> Self {
        Self::constant(re)
    }
    #[inline(always)]
    fn scale(self, factor: &f64) -> Self {
        self * *factor
    }
    #[inline(always)]
    fn mul_add(&self, a: Self, b: Self) -> Self {
        *self * a + b
    }
    #[inline(always)]
    fn recip(&self) -> Self {
        let r = self.re.recip();
        self.chain(r, -r * r)
    }
    #[inline(always)]
    fn powi(&self, n: i32) -> Self {
        match n {
            0 => Self::one(),
            1 => *self,
            2 => *self * *self,
            _ => {
                let p3 = self.re.powi(n - 3);
                let x = self.re;
                self.chain(p3 * x * x * x, p3 * x * x * n as f64)
            }
        }
    }
    #[inline(always)]
    fn powf(&self, n: f64) -> Self {
        if n == 0.0 {
            Self::one()
        } else if n == 1.0 {
            *self
        } else if (n - 2.0).abs() < f64::EPSILON {
            *self * *self
        } else {
            let p3 = self.re.powf(n - 3.0);
            let x = self.re;
            self.chain(p3 * x * x * x, p3 * x * x * n)
        }
    }
    #[inline(always)]
    fn sqrt(&self) -> Self {
        let f0 = self.re.sqrt();
        self.chain(f0, f0 * self.re.recip() * 0.5)
    }
    #[inline(always)]
    fn cbrt(&self) -> Self {
        let f0 = self.re.cbrt();
        self.chain(f0, f0 * self.re.recip() * (1.0 / 3.0))
    }
    #[inline(always)]
    fn exp(&self) -> Self {
        let f = self.re.exp();
        self.chain(f, f)
    }
    #[inline(always)]
    fn exp2(&self) -> Self {
        let f = self.re.exp2();
        self.chain(f, f * std::f64::consts::LN_2)
    }
    #[inline(always)]
    fn exp_m1(&self) -> Self {
        self.chain(self.re.exp_m1(), self.re.exp())
    }
    #[inline(always)]
    fn ln(&self) -> Self {
        self.chain(self.re.ln(), self.re.recip())
    }
    #[inline(always)]
    fn log(&self, base: f64) -> Self {
        self.chain(self.re.log(base), self.re.recip() / base.ln())
    }
    #[inline(always)]
    fn log2(&self) -> Self {
        self.chain(self.re.log2(), self.re.recip() / std::f64::consts::LN_2)
    }
    #[inline(always)]
    fn log10(&self) -> Self {
        self.chain(self.re.log10(), self.re.recip() / std::f64::consts::LN_10)
    }
    #[inline(always)]
    fn ln_1p(&self) -> Self {
        self.chain(self.re.ln_1p(), (self.re + 1.0).recip())
    }
    #[inline(always)]
    fn sin(&self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c)
    }
    #[inline(always)]
    fn cos(&self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s)
    }
    #[inline(always)]
    fn sin_cos(&self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }
    #[inline(always)]
    fn tan(&self) -> Self {
        let (s, c) = self.sin_cos();
        s / c
    }
    #[inline(always)]
    fn asin(&self) -> Self {
        let x = self.re;
        self.chain(x.asin(), (1.0 - x * x).recip().sqrt())
    }
    #[inline(always)]
    fn acos(&self) -> Self {
        let x = self.re;
        self.chain(x.acos(), -(1.0 - x * x).recip().sqrt())
    }
    #[inline(always)]
    fn atan(&self) -> Self {
        let x = self.re;
        self.chain(x.atan(), (1.0 + x * x).recip())
    }
    #[inline(always)]
    fn atan2(&self, other: Self) -> Self {
        // d atan2(y, x) = (x dy - y dx) / (x^2 + y^2)
        let (y, x) = (self.re, other.re);
        let r2 = (x * x + y * y).recip();
        let mut eps = [0.0; N];
        for k in 0..N {
            eps[k] = (x * self.eps[k] - y * other.eps[k]) * r2;
        }
        Self {
            re: y.atan2(x),
            eps,
        }
    }
    #[inline(always)]
    fn sinh(&self) -> Self {
        self.chain(self.re.sinh(), self.re.cosh())
    }
    #[inline(always)]
    fn cosh(&self) -> Self {
        self.chain(self.re.cosh(), self.re.sinh())
    }
    #[inline(always)]
    fn tanh(&self) -> Self {
        let t = self.re.tanh();
        self.chain(t, 1.0 - t * t)
    }
    #[inline(always)]
    fn asinh(&self) -> Self {
        let x = self.re;
        self.chain(x.asinh(), (1.0 + x * x).recip().sqrt())
    }
    #[inline(always)]
    fn acosh(&self) -> Self {
        let x = self.re;
        self.chain(x.acosh(), (x * x - 1.0).recip().sqrt())
    }
    #[inline(always)]
    fn atanh(&self) -> Self {
        let x = self.re;
        self.chain(x.atanh(), (1.0 - x * x).recip())
    }
    fn sph_j0(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            Self::one() - *self * *self / 6.0
        } else {
            self.sin() / *self
        }
    }
    fn sph_j1(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            *self / 3.0
        } else {
            let (s, c) = self.sin_cos();
            (s - *self * c) / (*self * *self)
        }
    }
    fn sph_j2(&self) -> Self {
        if self.re.abs() < f64::EPSILON {
            *self * *self / 15.0
        } else {
            let (s, c) = self.sin_cos();
            let s2 = *self * *self;
            ((s - *self * c) * 3.0 - s2 * s) / (s2 * *self)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::real::{val, DualSVec64};

    type L2 = Lanes<2>;

    /// Every rule against a central difference (h = 1e-6: truncation ~h^2 f''' ~ 1e-12,
    /// round-off ~1e-16 / h = 1e-10; tolerance 1e-7 relative), in both lanes.
    #[test]
    fn rules_match_central_differences() {
        let fs: Vec<(&str, fn(L2) -> L2, f64)> = vec![
            ("recip", |x| x.recip(), 0.7),
            ("powi5", |x| x.powi(5), 0.7),
            ("powi-3", |x| x.powi(-3), 0.7),
            ("powf", |x| x.powf(-1.37), 0.7),
            ("sqrt", |x| x.sqrt(), 0.7),
            ("cbrt", |x| x.cbrt(), 0.7),
            ("exp", |x| x.exp(), 0.7),
            ("exp2", |x| x.exp2(), 0.7),
            ("exp_m1", |x| x.exp_m1(), 0.7),
            ("ln", |x| x.ln(), 0.7),
            ("log", |x| x.log(3.0), 0.7),
            ("log2", |x| x.log2(), 0.7),
            ("log10", |x| x.log10(), 0.7),
            ("ln_1p", |x| x.ln_1p(), 0.7),
            ("sin", |x| x.sin(), 0.7),
            ("cos", |x| x.cos(), 0.7),
            ("tan", |x| x.tan(), 0.7),
            ("asin", |x| x.asin(), 0.3),
            ("acos", |x| x.acos(), 0.3),
            ("atan", |x| x.atan(), 0.7),
            ("sinh", |x| x.sinh(), 0.7),
            ("cosh", |x| x.cosh(), 0.7),
            ("tanh", |x| x.tanh(), 0.7),
            ("asinh", |x| x.asinh(), 0.7),
            ("acosh", |x| x.acosh(), 1.7),
            ("atanh", |x| x.atanh(), 0.3),
            ("sph_j0", |x| x.sph_j0(), 0.7),
            ("sph_j1", |x| x.sph_j1(), 0.7),
            ("sph_j2", |x| x.sph_j2(), 0.7),
            ("div", |x| (x * 3.0 + 1.0) / (x * x - 2.0), 0.7),
            ("rem", |x| (x * 7.0) % 2.0, 0.7),
            ("atan2", |x| (x * x).atan2(x - 2.0), 0.7),
            (
                "mixed",
                |x| (x.sin() * x.exp()).sqrt() - x.abs() * x.ln(),
                0.7,
            ),
        ];
        for (name, f, x0) in fs {
            let x = L2::new(x0, [1.0, -2.0]);
            let y = f(x);
            let h = 1e-6;
            let fd = (f(L2::constant(x0 + h)).re - f(L2::constant(x0 - h)).re) / (2.0 * h);
            let tol = 1e-7 * fd.abs().max(1.0);
            assert!((y.eps[0] - fd).abs() < tol, "{name}: {} vs {fd}", y.eps[0]);
            assert!((y.eps[1] + 2.0 * fd).abs() < 2.0 * tol, "{name}: lane 2");
            assert!(
                (y.re - f(L2::constant(x0)).re).abs() == 0.0,
                "{name}: value"
            );
        }
    }

    /// The same expression in `Lanes` and in num-dual's `DualSVec64`: the same values and
    /// derivatives to round-off (the rules are num-dual's; only the evaluation order of a
    /// few products differs).
    #[test]
    fn agrees_with_num_dual() {
        fn f<T: crate::physics::real::Real>(x: T, y: T) -> T {
            let r = (x * x + y * y).sqrt();
            (y.atan2(x) + r.powf(-1.5) * x.sin_cos().1) * (r.ln() - y.tanh()) / (x + 3.0)
        }
        let (a, b) = (0.83, -0.41);
        let l = f(L2::constant(a).derivative(0), L2::constant(b).derivative(1));
        let d = f(
            DualSVec64::<2>::from(a).derivative(0),
            DualSVec64::<2>::from(b).derivative(1),
        );
        let de = d
            .eps
            .unwrap_generic(nalgebra::Const::<2>, nalgebra::Const::<1>);
        assert!((l.re - val(d)).abs() <= 1e-15 * l.re.abs());
        for k in 0..2 {
            assert!(
                (l.eps[k] - de[k]).abs() <= 1e-14 * de[k].abs().max(1.0),
                "lane {k}"
            );
        }
    }
}
