//! Adam (Kingma & Ba 2015) with bias correction, and a cosine learning-rate schedule.

/// Learning rate against step: cosine decay from `lr0` to `lr_min` over `steps`, after a
/// linear warm-up of `warmup` steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    pub lr0: f64,
    pub lr_min: f64,
    pub steps: usize,
    pub warmup: usize,
}

impl Schedule {
    /// The rate at step `t` (0-based).
    pub fn lr(&self, t: usize) -> f64 {
        if t < self.warmup {
            return self.lr0 * (t + 1) as f64 / self.warmup as f64;
        }
        let span = self.steps.saturating_sub(self.warmup).max(1) as f64;
        let x = ((t - self.warmup) as f64 / span).min(1.0);
        self.lr_min + 0.5 * (self.lr0 - self.lr_min) * (1.0 + (std::f64::consts::PI * x).cos())
    }
}

/// Adam's state for one parameter vector.
#[derive(Clone, Debug)]
pub struct Adam {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    m: Vec<f64>,
    v: Vec<f64>,
    t: u64,
}

impl Adam {
    /// Standard moments (0.9, 0.999, 1e-8) for `n` parameters.
    pub fn new(n: usize) -> Self {
        Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// One update of `params` along `grad` at rate `lr`.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64], lr: f64) {
        assert_eq!(params.len(), self.m.len());
        assert_eq!(grad.len(), self.m.len());
        self.t += 1;
        let b1t = 1.0 - self.beta1.powi(self.t as i32);
        let b2t = 1.0 - self.beta2.powi(self.t as i32);
        for i in 0..params.len() {
            self.m[i] = self.beta1 * self.m[i] + (1.0 - self.beta1) * grad[i];
            self.v[i] = self.beta2 * self.v[i] + (1.0 - self.beta2) * grad[i] * grad[i];
            let mh = self.m[i] / b1t;
            let vh = self.v[i] / b2t;
            params[i] -= lr * mh / (vh.sqrt() + self.eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Adam on a convex quadratic reaches its minimum; the schedule's ends are its bounds.
    #[test]
    fn adam_minimises_a_quadratic() {
        let target = [1.5, -0.25, 3.0];
        let mut p = vec![0.0; 3];
        let mut opt = Adam::new(3);
        let s = Schedule {
            lr0: 0.05,
            lr_min: 1e-4,
            steps: 3000,
            warmup: 10,
        };
        for t in 0..3000 {
            let g: Vec<f64> = (0..3)
                .map(|i| 2.0 * (p[i] - target[i]) * (i + 1) as f64)
                .collect();
            opt.step(&mut p, &g, s.lr(t));
        }
        for i in 0..3 {
            assert!((p[i] - target[i]).abs() < 1e-3, "{p:?}");
        }
        assert!((s.lr(10) - 0.05).abs() < 1e-12);
        assert!((s.lr(3000) - 1e-4).abs() < 1e-12);
    }
}
