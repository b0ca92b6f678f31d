//! Small neural networks for the learned SINFONIA arms: a tanh MLP, Adam, weight files.
//!
//! Our own implementation, not candle or burn: the networks are tiny (3x64 tanh, ~8.9k
//! weights), every map evaluates them one state at a time inside a Kepler/Magnus window
//! (where a tensor library's per-call dispatch would dominate), and the maps need the
//! forward pass over any [`Real`](crate::physics::real::Real) scalar so that fits
//! differentiate through the network by forward-mode AD with no second implementation.
//! Training uses batched products from `matrixmultiply` (nalgebra's own GEMM kernel, already
//! in the dependency tree) on fixed chunks of samples, reduced in chunk order, so a gradient
//! is the same bits whatever the thread count. The measured comparison against candle for one
//! training step of a 3x64 tanh MLP is in [`mlp`]'s doc.

pub mod adam;
pub mod batches;
pub mod mlp;
pub mod sympnet;
pub mod weights;

pub use adam::{Adam, Schedule};
pub use batches::Batches;
pub use mlp::Mlp;
pub use sympnet::SympNet;
