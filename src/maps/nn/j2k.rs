//! SINFONIA-J2K: the operator-side map (paper Sec. 3.4, SPEC 4) with its least squares
//! replaced by an optimiser, two ways: the same tensor-Chebyshev dictionary (d = 8, 165
//! features) with its coefficients fitted by Adam, and a 3x64 tanh MLP encoder in place of
//! the dictionary. Both decode exactly as the landed J2K (frame components over J2K's
//! amplitude prior, then `PhiK_h`; `+proj` with J2K's own flux targets), on the same data
//! draws as the least-squares rows (seed N uses J2K's draw `DEFAULT_SEED + N - 1`, the draw of
//! `j2k-d8:seed=...` in `examples/j1_j2k_table.rs`).
//!
//! The dictionary model is a linear layer on the features (`c = W psi + b`; `b` duplicates
//! the constant feature and is folded into it), trained from zero (`nn-j2k-adam`) or from the
//! least-squares solution (`nn-j2k-adam:init=ls`: does Adam keep the optimum it is given?).
//!
//! Ids: `nn-j2k-adam[:init=ls][,seed=N][+proj]`, `nn-j2k-mlp[:seed=N][+proj]`, at `@isco`.

use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::j2k::{
    dictionary, encode, invariants, n_features, to_box, training_data, J2k, J2kConfig, OnF64,
    DEFAULT_SEED,
};
use crate::maps::registry::{ArmContext, ArmFamily, FitArm, FitCapabilities};
use crate::maps::WindowMap;
use crate::nn::{weights::Weights, Adam, Batches, Mlp, Schedule};
use crate::physics::real::Real;
use crate::physics::system::{Drag, ForceLaw, State, System};
use std::sync::Arc;
use std::time::Instant;

/// Version of this training code (part of the key).
pub const CODE_VERSION: &str = "nn-j2k-v1";
/// Dictionary degree of the Adam row (the paper's d = 8).
pub const DEGREE: usize = 8;

/// Which optimiser-side J2K.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Learner {
    /// The dictionary's coefficients by Adam (from zero, or from least squares).
    Adam { from_ls: bool },
    /// An MLP encoder in place of the dictionary.
    Mlp,
}

/// A training configuration (every field is in the key).
#[derive(Clone, Debug, PartialEq)]
pub struct J2kNnConfig {
    pub learner: Learner,
    pub seed: u64,
    pub steps: usize,
    pub batch: usize,
    pub lr0: f64,
    pub lr_min: f64,
    pub hidden: Vec<usize>,
}

impl J2kNnConfig {
    /// Defaults: 20,000 Adam steps (the paper's J1 schedule), batch 256, cosine 1e-3 -> 1e-6
    /// (from least squares: 1e-5 -> 1e-7, a fine-tune); the encoder 3x64 tanh.
    pub fn new(learner: Learner, seed: u64) -> Self {
        let (lr0, lr_min) = match learner {
            Learner::Adam { from_ls: true } => (1e-5, 1e-7),
            _ => (1e-3, 1e-6),
        };
        J2kNnConfig {
            learner,
            seed,
            steps: 20_000,
            batch: 256,
            lr0,
            lr_min,
            hidden: vec![64, 64, 64],
        }
    }

    /// The least-squares configuration of the same data draw.
    pub fn data_cfg(&self, sys: &System) -> J2kConfig {
        let mut c = J2kConfig::new(sys, DEGREE);
        c.seed = DEFAULT_SEED + self.seed - 1;
        c
    }

    pub fn sizes(&self) -> Vec<usize> {
        match self.learner {
            Learner::Adam { .. } => vec![n_features(DEGREE), 4],
            Learner::Mlp => {
                let mut s = vec![3];
                s.extend_from_slice(&self.hidden);
                s.push(4);
                s
            }
        }
    }

    pub fn file_name(&self) -> String {
        let k = match self.learner {
            Learner::Adam { from_ls: false } => "adam",
            Learner::Adam { from_ls: true } => "adam-ls",
            Learner::Mlp => "mlp",
        };
        format!("nn-j2k-{k}-isco-s{}.bin", self.seed)
    }

    pub fn key(&self, sys: &System, law: &ForceLaw<f64>) -> String {
        let d = self.data_cfg(sys);
        format!(
            "{CODE_VERSION};learner={:?};seed={};sizes={:?};steps={};batch={};lr={:e}->{:e};data=j2k:{}:n={},seed={},h={:016x};sys=nu{:e},r0{:e};law={law:?}",
            self.learner,
            self.seed,
            self.sizes(),
            self.steps,
            self.batch,
            self.lr0,
            self.lr_min,
            crate::maps::j2k::CODE_VERSION,
            d.n_train,
            d.seed,
            d.h.to_bits(),
            sys.nu,
            sys.r0
        )
    }
}

/// A training run's measurements.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct J2kNnReport {
    pub file: String,
    pub seed: u64,
    pub wall_s: f64,
    /// Relative training residual `|pred - Y| / |Y|` (the least-squares row's figure).
    pub residual: f64,
    /// The least-squares fit's residual on the same draw.
    pub residual_ls: f64,
}

/// Train one optimiser-side J2K.
pub fn train(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &J2kNnConfig,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<(Weights, J2kNnReport)> {
    let t0 = Instant::now();
    if cfg.seed == 0 || cfg.batch == 0 || cfg.steps == 0 {
        return Err(Error::domain(
            "training",
            format!("{cfg:?}"),
            "need seed >= 1, batch > 0, steps > 0",
        ));
    }
    let dc = cfg.data_cfg(sys);
    let (states, ws, _, _) = training_data(sys, law, &dc)?;
    let ls = J2k::train(sys, law, &dc)?;
    let (lo, hi) = (dc.annulus.lo(), dc.annulus.hi());
    let y: Vec<[f64; 4]> = states
        .iter()
        .zip(&ws)
        .map(|(z, w)| encode(law, z, w, dc.h))
        .collect();
    let ni = cfg.sizes()[0];
    let mut xs = vec![0.0; states.len() * ni];
    for (i, z) in states.iter().enumerate() {
        let (x, _, _) = invariants(z);
        let row = &mut xs[i * ni..(i + 1) * ni];
        match cfg.learner {
            Learner::Adam { .. } => dictionary(&x, &lo, &hi, DEGREE, row),
            Learner::Mlp => row.copy_from_slice(&to_box(&x, &lo, &hi)),
        }
    }
    let mut net = match cfg.learner {
        Learner::Adam { from_ls } => {
            let mut n = Mlp::zeros(&cfg.sizes())?;
            if from_ls {
                let nf = n_features(DEGREE);
                let p = n.params_mut();
                for f in 0..nf {
                    for k in 0..4 {
                        p[k * nf + f] = ls.coef[f * 4 + k];
                    }
                }
            }
            n
        }
        Learner::Mlp => Mlp::glorot(&cfg.sizes(), cfg.seed, false)?,
    };
    let mut opt = Adam::new(net.params().len());
    let sched = Schedule {
        lr0: cfg.lr0,
        lr_min: cfg.lr_min,
        steps: cfg.steps,
        warmup: 100.min(cfg.steps / 10),
    };
    let mut batches = Batches::new(
        states.len(),
        cfg.batch,
        cfg.seed.wrapping_mul(0x2545_F491_4F6C_DD1D),
    );
    for step in 0..cfg.steps {
        let idx = batches.next_batch();
        let bx: Vec<f64> = idx
            .iter()
            .flat_map(|&i| xs[i * ni..(i + 1) * ni].to_vec())
            .collect();
        let nb = cfg.batch as f64;
        let (l, g) = net.loss_grad(&bx, |j, o, d| {
            let t = &y[idx[j]];
            let mut l = 0.0;
            for k in 0..4 {
                let e = o[k] - t[k];
                l += e * e;
                d[k] = 2.0 * e / nb;
            }
            l / nb
        });
        opt.step(net.params_mut(), &g, sched.lr(step));
        if step % 2000 == 0 {
            progress(step, cfg.steps, l);
        }
    }
    let out = net.forward_batch(&xs);
    let (mut num, mut den) = (0.0, 0.0);
    for i in 0..states.len() {
        for k in 0..4 {
            num += (out[4 * i + k] - y[i][k]).powi(2);
            den += y[i][k] * y[i][k];
        }
    }
    let report = J2kNnReport {
        file: cfg.file_name(),
        seed: cfg.seed,
        wall_s: t0.elapsed().as_secs_f64(),
        residual: (num / den).sqrt(),
        residual_ls: ls.residual,
    };
    Ok((
        Weights {
            key: cfg.key(sys, law),
            net,
            extra: vec![report.residual, report.residual_ls],
        },
        report,
    ))
}

/// A parsed id.
#[derive(Clone, Debug, PartialEq)]
pub struct NnJ2kId {
    pub cfg: J2kNnConfig,
    pub proj: bool,
}

impl NnJ2kId {
    pub fn parse(id: &str, sys: &System, rule: &WindowRule) -> Result<NnJ2kId> {
        let (stem, opts, proj) = super::id_parts(id);
        let mlp = match stem {
            "nn-j2k-adam" => false,
            "nn-j2k-mlp" => true,
            _ => {
                return Err(Error::domain(
                    "arm",
                    id,
                    &format!("unknown learned J2K arm; known: {}", NnJ2k::IDS),
                ))
            }
        };
        let mut from_ls = false;
        let mut seed = 1;
        for o in opts {
            match o.split_once('=') {
                Some(("seed", s)) => seed = super::seed_option(s, o, id)?,
                Some(("init", "ls")) if !mlp => from_ls = true,
                _ => {
                    return Err(Error::domain(
                        "arm option",
                        format!("{o:?} in {id:?}"),
                        if mlp {
                            "nn-j2k-mlp takes seed=N"
                        } else {
                            "nn-j2k-adam takes init=ls and seed=N"
                        },
                    ))
                }
            }
        }
        super::require_isco(id, sys, rule, "the learned J2K map")?;
        let learner = if mlp {
            Learner::Mlp
        } else {
            Learner::Adam { from_ls }
        };
        Ok(NnJ2kId {
            cfg: J2kNnConfig::new(learner, seed),
            proj,
        })
    }

    /// The network-off row: the least-squares J2K of the same draw for seed 1 (`j2k-d8`).
    pub fn network_off(&self) -> String {
        if self.proj {
            "j2k-d8+proj".into()
        } else {
            "j2k-d8".into()
        }
    }
}

/// A learned J2K arm: the landed J2K map with learned coefficients or encoder.
#[derive(Clone, Debug)]
pub struct NnJ2k {
    pub id: String,
    pub map: Arc<J2k>,
}

impl NnJ2k {
    pub fn from_id(
        id: &str,
        sys: &System,
        law: &ForceLaw<f64>,
        rule: &WindowRule,
    ) -> Result<NnJ2k> {
        let nn = NnJ2kId::parse(id, sys, rule)?;
        let w = super::load_named(&nn.cfg.file_name(), &nn.cfg.key(sys, law))?;
        let dc = nn.cfg.data_cfg(sys);
        let mut m = J2k {
            h: dc.h,
            annulus: dc.annulus,
            seed: dc.seed,
            n_train: dc.n_train,
            ..J2k::identity(law, nn.proj)
        };
        match nn.cfg.learner {
            Learner::Adam { .. } => {
                let nf = n_features(DEGREE);
                let p = w.net.params();
                let mut coef = vec![0.0; nf * 4];
                for f in 0..nf {
                    for k in 0..4 {
                        coef[f * 4 + k] = p[k * nf + f];
                    }
                }
                // the bias onto the constant feature T0 T0 T0 = 1
                for k in 0..4 {
                    coef[k] += p[4 * nf + k];
                }
                m.degree = Some(DEGREE);
                m.coef = coef;
            }
            Learner::Mlp => {
                m.degree = Some(0);
                m.encoder = Some(Arc::new(w.net.clone()));
            }
        }
        m.residual = w.extra.first().copied().unwrap_or(f64::NAN);
        Ok(NnJ2k {
            id: id.to_string(),
            map: Arc::new(m),
        })
    }

    /// The predicted interaction-picture endpoint (for tests).
    pub fn predict_w(&self, z: &State) -> Result<State> {
        self.map.predict_w(z)
    }
}

impl WindowMap<f64> for NnJ2k {
    fn id(&self) -> String {
        self.id.clone()
    }
    fn step(&self, z: &[f64; 4], h: f64) -> Result<[f64; 4]> {
        self.map.step(z, h)
    }
}

impl ArmFamily for NnJ2k {
    const PREFIX: &'static str = "nn-j2k";
    const IDS: &'static str = "nn-j2k-adam[:init=ls][+proj], nn-j2k-mlp[+proj]";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        NnJ2k::from_id(id, cx.sys, cx.law, cx.rule)
    }
}

/// As the landed J2K: f64 only, the trial rate by the shift.
impl FitArm for NnJ2k {
    type Lifted<T: Real> = OnF64<T>;
    /// f64 only, the trial rate by the shift.
    const CAPABILITIES: FitCapabilities = FitCapabilities {
        differentiable: false,
        generator_entry: false,
    };
    fn law(&self) -> ForceLaw<f64> {
        self.map.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<OnF64<T>> {
        FitArm::lift_with(&self.map, drag, eps)
    }
}
