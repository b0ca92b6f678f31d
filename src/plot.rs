//! Figures (plotters). TODO(helper).
