//! The scalar type of every generic physics routine.
//!
//! Forces, the Kepler flow, the maps and the projection are written once over [`Real`]:
//! `f64` for production runs, `num_dual` dual numbers for exact forward-mode derivatives
//! (Kepler Jacobians, pull-backs of vector fields, fit gradients through a whole chain).

pub use num_dual::{Dual, Dual64, DualNum, DualSVec64, DualStruct, DualVec};

/// A real scalar, `f64` or a (nested) dual number over `f64`.
pub trait Real: DualNum<Primitive = f64> + Copy + Send + Sync + 'static {}
impl<T: DualNum<Primitive = f64> + Copy + Send + Sync + 'static> Real for T {}

/// Constant of type `T`.
#[inline(always)]
pub fn c<T: Real>(x: f64) -> T {
    T::from(x)
}

/// The `f64` value (real part) of any scalar.
#[inline(always)]
pub fn val<T: Real>(x: T) -> f64 {
    let r: f64 = x.re();
    r
}

/// Lift an `f64` array to `T`.
#[inline(always)]
pub fn lift<T: Real, const N: usize>(z: &[f64; N]) -> [T; N] {
    let mut out = [T::zero(); N];
    for i in 0..N {
        out[i] = T::from(z[i]);
    }
    out
}

/// Real parts of a `T` array.
#[inline(always)]
pub fn vals<T: Real, const N: usize>(z: &[T; N]) -> [f64; N] {
    let mut out = [0.0; N];
    for i in 0..N {
        out[i] = val(z[i]);
    }
    out
}
