//! Truth solves (DOP853 dense output). TODO(helper).
