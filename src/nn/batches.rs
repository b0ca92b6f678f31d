//! Seeded minibatches: an epoch-wise shuffled order of the samples, cut into batches (a
//! batch that would run past the end starts a new epoch with a fresh shuffle).

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Minibatch indices of `n` samples, `batch` at a time, from `seed`.
pub struct Batches {
    order: Vec<usize>,
    pos: usize,
    batch: usize,
    rng: ChaCha8Rng,
}

impl Batches {
    pub fn new(n: usize, batch: usize, seed: u64) -> Self {
        assert!(batch >= 1 && batch <= n, "batch {batch} of {n} samples");
        Batches {
            order: (0..n).collect(),
            pos: n,
            batch,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// The next batch of sample indices.
    pub fn next_batch(&mut self) -> &[usize] {
        if self.pos + self.batch > self.order.len() {
            self.order.shuffle(&mut self.rng);
            self.pos = 0;
        }
        let b = &self.order[self.pos..self.pos + self.batch];
        self.pos += self.batch;
        b
    }
}
