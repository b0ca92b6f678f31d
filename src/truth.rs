//! Truth solves (DOP853 dense output). TEMPORARY STUB (replaced by the integ branch).
use crate::error::Result;
use crate::system::{ForceLaw, System};
pub struct Truth;
impl Truth {
    pub fn solve(_s: &System, _l: &ForceLaw<f64>, _t: f64, _r: f64) -> Result<Truth> {
        unimplemented!()
    }
    pub fn angle_at(&self, _t: f64) -> Result<f64> {
        unimplemented!()
    }
}
