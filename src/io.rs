//! Phase histories and atomic file output. TODO(helper).
