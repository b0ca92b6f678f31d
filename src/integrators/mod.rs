//! Fixed-step and adaptive classical integrators. TODO(helper).
