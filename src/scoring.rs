//! Scoring protocol (SPEC 2). TODO(helper): implement.

use crate::error::Result;
use crate::system::State;

/// A reference trajectory that can be evaluated at any time of its range (dense output).
pub trait Reference: Sync {
    /// State at time `t`; an error outside `[0, t_max]` (never extrapolated).
    fn state_at(&self, t: f64) -> Result<State>;
    /// End of the reference's range.
    fn t_max(&self) -> f64;
}
