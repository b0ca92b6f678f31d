//! Training of the learned J2 arms from one-window force-law solves only (no trajectory).
//!
//! Data: seeded states of the J2K training annulus, each with its window h (T_isco, one
//! orbit `T_orb(z)`, or log-uniform in `[T_isco, 4 T_orb(z)]` for the network trained across
//! windows), the exact interaction-picture endpoint `W_true(z) = PhiK_{-h}(Phi_true_h(z))`
//! (a Taylor-20 solve of the full force law, [`TRUTH_PER_ORBIT`] substeps per orbit, checked
//! against DOP853 in the tests), and the base map's own endpoint `exp(V_base)(z)`.
//!
//! Distillation, with the loss on the model's own exponential:
//! `mean |(exp(V_base + A rho)(z) - W_true(z)) / A|^2` in the frame of z. Its minimiser is
//! found by Adam on the regression `rho(x) ~ (W_true - exp(V_base)(z)) / A - c`, where the
//! offsets `c` are the measured nonlinearity of the exponential in rho (`exp(V_base + A rho)
//! - exp(V_base) - A rho`, in prior units, ~|DV| ~ 1e-4 of the correction at one orbit),
//! recomputed with the exact model at the start of each of [`TrainConfig::rounds`] rounds
//! (defect correction): at its fixed point the regression residual is the own-exponential
//! residual. The exact own-exponential loss is reported on held-out states.
//!
//! The secular-aware fine-tune adds `(dphi_E^2 + dphi_L^2) / S^2` (see [`super::secular`]),
//! the panel's predicted accumulated radians, to the pointwise loss, with the panel's own
//! offsets from the exact model refreshed likewise.

use super::field::{to_frame, InputBox, Prior, ResidualField};
use super::secular::Panel;
use crate::error::{Error, Result};
use crate::maps::j1;
use crate::maps::j2::{Generator, J2};
use crate::maps::j2k::{draw_states, Annulus};
use crate::nn::{weights::Weights, Adam, Batches, Mlp, Schedule};
use crate::physics::kepler::flow_f64;
use crate::physics::system::{t_orb, ForceLaw, State, System};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

/// Version of the training code: part of every weight file's key.
pub const CODE_VERSION: &str = "nn-j2-v1";
/// Seed of the training and validation states (the same for every network seed, so seeds
/// differ by initialisation and batch order alone).
pub const DATA_SEED: u64 = 20_261_217;
/// Taylor-20 substeps per orbit of the truth (step ~T_orb/48: terms fall as ~0.1^k).
pub const TRUTH_PER_ORBIT: f64 = 48.0;
pub const TRUTH_ORDER: usize = 20;
/// Span of the secular panel, as a fraction of t_coal.
pub const PANEL_FRAC: f64 = 0.9;

/// What the network represents.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// The whole generator learned (`V = A rho`; the paper's "unconstrained neural
    /// Magnusian"), exponentiated by the converged implicit midpoint.
    Whole,
    /// `V = V_base + A rho` on a network-free Magnus base.
    Residual,
}

/// The network-free base of a residual (or the exponential of the whole generator).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Base {
    /// `exp1(chi1)`, the paper's single implicit-midpoint step.
    Exp1,
    /// `exp1(Omega1 + Omega2)`.
    Omega21,
    /// `exp(chi1)` converged (ours).
    Exp,
    /// `exp(Omega1 + Omega2)` converged (ours).
    Omega2,
}

impl Base {
    pub fn name(&self) -> &'static str {
        match self {
            Base::Exp1 => "exp1",
            Base::Omega21 => "omega2-1",
            Base::Exp => "exp",
            Base::Omega2 => "omega2",
        }
    }
    pub fn parse(s: &str) -> Option<Base> {
        Some(match s {
            "exp1" => Base::Exp1,
            "omega2-1" => Base::Omega21,
            "exp" => Base::Exp,
            "omega2" => Base::Omega2,
            _ => return None,
        })
    }
    /// The network-free arm's id.
    pub fn j2_id(&self) -> String {
        format!("j2-{}", self.name())
    }
}

/// The windows a network is trained for.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TrainWindow {
    /// Fixed `T_isco`.
    Isco,
    /// One orbit of the window's start state.
    Orbit,
    /// Log-uniform in `[T_isco, 4 T_orb(z)]` (the window an input of the network).
    Ladder,
}

impl TrainWindow {
    pub fn name(&self) -> &'static str {
        match self {
            TrainWindow::Isco => "isco",
            TrainWindow::Orbit => "orbit",
            TrainWindow::Ladder => "ladder",
        }
    }
}

/// A training run's configuration: every input that the weight file's key records.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainConfig {
    pub kind: Kind,
    pub base: Base,
    pub window: TrainWindow,
    pub secular: bool,
    pub seed: u64,
    pub hidden: Vec<usize>,
    pub n_train: usize,
    pub n_val: usize,
    pub batch: usize,
    /// Distillation steps, in `rounds` rounds of defect correction.
    pub steps: usize,
    pub rounds: usize,
    pub lr0: f64,
    pub lr_min: f64,
    /// Secular fine-tune: steps, panel size, scale S (rad), initial rate.
    pub sec_steps: usize,
    pub sec_panel: usize,
    pub sec_scale: f64,
    pub sec_lr0: f64,
    pub annulus: Annulus,
}

impl TrainConfig {
    /// Defaults: 3x64 tanh, 8,192 training and 1,024 held-out states, batch 256, 6,000 Adam
    /// steps (20,000 for the whole generator, 60,000 for the ladder) in 3 rounds, cosine 1e-3 -> 1e-5; fine-tune 4,000 steps from 3e-4 on a 48-state
    /// panel with S = 1e-3 rad.
    pub fn new(kind: Kind, base: Base, window: TrainWindow, secular: bool, seed: u64) -> Self {
        TrainConfig {
            kind,
            base,
            window,
            secular,
            seed,
            hidden: vec![64, 64, 64],
            n_train: 8192,
            n_val: 1024,
            batch: 256,
            // the whole generator: the paper's 2e4 Adam steps (its Sec. 3); at 6,000 its
            // secular defect is still a systematic bias of one sign (29-41 rad chained, all
            // 27 checkpoints of 3 seeds positive: examples/j2_checkpoints.rs, issue 34.3).
            // The ladder: 60,000, where its held-out loss (0.5-1.1e-4) is at or below the
            // paper's 2.3-2.6e-4; at 6,000 (2.6-5.0e-3) and 20,000 (6.4-7.0e-4) it is 10x and
            // 2.5x above it and the 4-orbit rung chains to 0.66 and 0.72 rad against the
            // paper's 0.126 (examples/ladder_steps.rs, issue 34)
            steps: match (kind, window) {
                (Kind::Whole, _) => 20_000,
                (_, TrainWindow::Ladder) => 60_000,
                _ => 6000,
            },
            rounds: 3,
            lr0: 1e-3,
            lr_min: 1e-5,
            sec_steps: 4000,
            sec_panel: 48,
            sec_scale: 1e-3,
            sec_lr0: 3e-4,
            annulus: Annulus::default(),
        }
    }

    /// Network widths, input first.
    pub fn sizes(&self) -> Vec<usize> {
        let n_in = if self.window == TrainWindow::Ladder {
            4
        } else {
            3
        };
        let mut s = vec![n_in];
        s.extend_from_slice(&self.hidden);
        s.push(4);
        s
    }

    /// The weight file's name, e.g. `nn-j2-res-omega2-secular-orbit-s2.bin`.
    pub fn file_name(&self) -> String {
        let mut s = String::from("nn-j2");
        if self.kind == Kind::Residual {
            s.push_str(if self.window == TrainWindow::Ladder {
                "-ladder"
            } else {
                "-res"
            });
            s.push('-');
            s.push_str(self.base.name());
        }
        if self.secular {
            s.push_str("-secular");
        }
        if self.window != TrainWindow::Ladder {
            s.push('-');
            s.push_str(self.window.name());
        }
        format!("{s}-s{}.bin", self.seed)
    }

    /// Every input of the run, spelt out.
    pub fn key(&self, sys: &System, law: &ForceLaw<f64>) -> String {
        let a = &self.annulus;
        format!(
            "{CODE_VERSION};kind={:?};base={};window={};secular={};seed={};sizes={:?};n_train={};n_val={};batch={};steps={};rounds={};lr={:e}->{:e};sec={},{},{:e},{:e};data_seed={DATA_SEED};truth=taylor{TRUTH_ORDER}x{TRUTH_PER_ORBIT}/orbit;annulus={:e},{:e},{:e},{:e};sys=nu{:e},r0{:e};law={law:?}",
            self.kind,
            self.base.name(),
            self.window.name(),
            self.secular,
            self.seed,
            self.sizes(),
            self.n_train,
            self.n_val,
            self.batch,
            self.steps,
            self.rounds,
            self.lr0,
            self.lr_min,
            self.sec_steps,
            self.sec_panel,
            self.sec_scale,
            self.sec_lr0,
            a.r_lo,
            a.r_hi,
            a.pr_half,
            a.pt_half,
            sys.nu,
            sys.r0,
        )
    }

    /// The map the network goes into (without its field), unprojected.
    pub fn base_map(&self, law: &ForceLaw<f64>) -> Result<J2<f64>> {
        match self.kind {
            Kind::Whole => {
                let mut m = J2::from_id("j2-exp1", *law)?;
                m.generator = Generator::Zero;
                Ok(m)
            }
            Kind::Residual => J2::from_id(&self.base.j2_id(), *law),
        }
    }

    /// The window of a training state (`u` a uniform draw, used by the ladder).
    fn h_of(&self, sys: &System, z: &State, u: f64) -> Result<f64> {
        Ok(match self.window {
            TrainWindow::Isco => sys.t_isco,
            TrainWindow::Orbit => t_orb(z)?,
            TrainWindow::Ladder => {
                let (lo, hi) = (sys.t_isco.ln(), (4.0 * t_orb(z)?).ln());
                (lo + (hi - lo) * u).exp()
            }
        })
    }

    /// Range of `ln k` (`k = h / T_orb`) that the ladder's input box spans.
    fn lnk_box(&self, sys: &System) -> Option<(f64, f64)> {
        match self.window {
            TrainWindow::Ladder => {
                let t_max = std::f64::consts::TAU * (self.annulus.r_hi * 1.01).powf(1.5);
                Some(((sys.t_isco / t_max).ln(), 4.0f64.ln()))
            }
            _ => None,
        }
    }
}

/// Windows of the ladder's secular panels (`None`: T_isco; `Some(k)`: k orbits).
pub const LADDER_PANELS: [Option<f64>; 6] =
    [None, Some(0.25), Some(0.5), Some(1.0), Some(2.0), Some(4.0)];

/// A secular panel with the network's inputs on it and the linear map from the network's
/// outputs to its predicted `(dphi_E, dphi_L)`.
struct SecPanel {
    p: Panel,
    xs: Vec<f64>,
    ge: Vec<[f64; 4]>,
    gl: Vec<[f64; 4]>,
}

impl SecPanel {
    fn new(p: Panel, field: &ResidualField) -> Result<SecPanel> {
        let mut xs = Vec::new();
        let mut amp = Vec::new();
        for (z, &h) in p.z.iter().zip(&p.h) {
            xs.extend(field.inputs_f64(z, h)?);
            amp.push(field.amplitudes_f64(z, h)?);
        }
        let np = p.z.len();
        let mut ge = vec![[0.0f64; 4]; np];
        let mut gl = vec![[0.0f64; 4]; np];
        for i in 0..np {
            let (gre, grl) = Panel::grads(&p.w_true[i]);
            let (qh, th, ..) = super::field::frame(&p.z[i]);
            for k in 0..4 {
                let mut f = [0.0; 4];
                f[k] = amp[i][k];
                let v = super::field::from_frame(&qh, &th, &f);
                let de: f64 = (0..4).map(|j| gre[j] * v[j]).sum();
                let dl: f64 = (0..4).map(|j| grl[j] * v[j]).sum();
                ge[i][k] = p.k[i] * de / p.de[i];
                gl[i][k] = p.k[i] * dl / p.dl[i];
            }
        }
        Ok(SecPanel { p, xs, ge, gl })
    }

    /// The part of the predicted phase linear in the network's outputs.
    fn lin(&self, net: &Mlp) -> (f64, f64) {
        let o = net.forward_batch(&self.xs);
        let (mut e, mut l) = (0.0, 0.0);
        for i in 0..self.ge.len() {
            for k in 0..4 {
                e += self.ge[i][k] * o[4 * i + k];
                l += self.gl[i][k] * o[4 * i + k];
            }
        }
        (e, l)
    }
}

/// `W_true(z)` of a window h: Taylor-20 of the full force law, then the Kepler flow back.
pub fn w_true(law: &ForceLaw<f64>, z: &State, h: f64) -> Result<State> {
    let n = ((TRUTH_PER_ORBIT * h / t_orb(z)?).ceil() as usize).max(2);
    let w = j1::taylor_flow(law, z, h, TRUTH_ORDER, n)?;
    flow_f64(&w, -h)
}

/// Training or held-out samples.
struct Data {
    z: Vec<State>,
    h: Vec<f64>,
    w: Vec<State>,
    u_base: Vec<State>,
    /// `W_true - exp(V_base)(z)` in z's frame.
    res: Vec<[f64; 4]>,
}

fn make_data(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &TrainConfig,
    base: &J2<f64>,
    states: Vec<State>,
    u: Vec<f64>,
) -> Result<Data> {
    let h = states
        .iter()
        .zip(&u)
        .map(|(z, &u)| cfg.h_of(sys, z, u))
        .collect::<Result<Vec<_>>>()?;
    let rows = states
        .par_iter()
        .zip(&h)
        .map(|(z, &h)| {
            let w = w_true(law, z, h)?;
            let ub = base.ip_endpoint(z, h)?;
            let d = [w[0] - ub[0], w[1] - ub[1], w[2] - ub[2], w[3] - ub[3]];
            Ok((w, ub, to_frame(z, &d)))
        })
        .collect::<Result<Vec<_>>>()?;
    let (mut w, mut u_base, mut res) = (Vec::new(), Vec::new(), Vec::new());
    for (a, b, c) in rows {
        w.push(a);
        u_base.push(b);
        res.push(c);
    }
    Ok(Data {
        z: states,
        h,
        w,
        u_base,
        res,
    })
}

/// A training run's measurements.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct TrainReport {
    pub file: String,
    pub seed: u64,
    pub wall_s: f64,
    pub data_s: f64,
    /// Held-out own-exponential loss, mean of `|(exp(V)(z) - W_true)/A|^2`, with the
    /// network off and on (the square root is the fit relative to the prior).
    pub val_loss_off: f64,
    pub val_loss: f64,
    /// The last round's training regression loss.
    pub train_loss: f64,
    /// Largest offset of the exponential's nonlinearity in rho (prior units) on the
    /// training set at the last defect correction.
    pub nonlinearity: f64,
    /// Panel-predicted accumulated phase `(dphi_E, dphi_L)` (rad): network off, after
    /// distillation, after the secular fine-tune.
    pub secular_off: (f64, f64),
    pub secular_plain: (f64, f64),
    pub secular_tuned: Option<(f64, f64)>,
    pub prior: Vec<f64>,
}

/// The map with a field.
fn with_field(base: &J2<f64>, field: Arc<ResidualField>) -> J2<f64> {
    let mut m = base.clone();
    m.residual = Some(field);
    m
}

/// Exact endpoints `exp(V_base + A rho)(z)` of the samples.
fn exact(map: &J2<f64>, z: &[State], h: &[f64]) -> Result<Vec<State>> {
    z.par_iter()
        .zip(h)
        .map(|(z, &h)| map.ip_endpoint(z, h))
        .collect()
}

/// Offsets of the nonlinearity: `to_frame(exact - u_base)/A - rho` per sample.
fn offsets(
    field: &ResidualField,
    exact: &[State],
    u_base: &[State],
    z: &[State],
    amp: &[[f64; 4]],
    xs: &[f64],
) -> Vec<[f64; 4]> {
    let o = field.net.forward_batch(xs);
    (0..z.len())
        .map(|i| {
            let d = [
                exact[i][0] - u_base[i][0],
                exact[i][1] - u_base[i][1],
                exact[i][2] - u_base[i][2],
                exact[i][3] - u_base[i][3],
            ];
            let f = to_frame(&z[i], &d);
            let mut c = [0.0; 4];
            for k in 0..4 {
                c[k] = f[k] / amp[i][k] - o[4 * i + k];
            }
            c
        })
        .collect()
}

/// Held-out own-exponential loss of `map` (prior units).
fn own_loss(map: &J2<f64>, d: &Data, amp: &[[f64; 4]]) -> Result<f64> {
    let u = exact(map, &d.z, &d.h)?;
    let mut s = 0.0;
    for i in 0..d.z.len() {
        let e = [
            u[i][0] - d.w[i][0],
            u[i][1] - d.w[i][1],
            u[i][2] - d.w[i][2],
            u[i][3] - d.w[i][3],
        ];
        let f = to_frame(&d.z[i], &e);
        for k in 0..4 {
            s += (f[k] / amp[i][k]).powi(2);
        }
    }
    Ok(s / d.z.len() as f64)
}

/// The training and validation data: one draw of states, fixed across seeds, and the time
/// spent making them.
fn train_data(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &TrainConfig,
    base: &J2<f64>,
) -> Result<(Data, Data)> {
    let n = cfg.n_train + cfg.n_val;
    let states = draw_states(&cfg.annulus, n, DATA_SEED);
    let mut rng = ChaCha8Rng::seed_from_u64(DATA_SEED ^ 0x5eed);
    let u: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
    let all = make_data(sys, law, cfg, base, states, u)?;
    let split = |lo: usize, hi: usize| Data {
        z: all.z[lo..hi].to_vec(),
        h: all.h[lo..hi].to_vec(),
        w: all.w[lo..hi].to_vec(),
        u_base: all.u_base[lo..hi].to_vec(),
        res: all.res[lo..hi].to_vec(),
    };
    Ok((split(0, cfg.n_train), split(cfg.n_train, n)))
}

/// The amplitude prior, measured on the training residuals.
fn amplitude_prior(tr: &Data, cfg: &TrainConfig) -> Result<Prior> {
    let mut la = Vec::new();
    let mut lk = Vec::new();
    for (z, &h) in tr.z.iter().zip(&tr.h) {
        let a = crate::physics::system::semi_major(z);
        la.push(a.ln());
        lk.push((h / t_orb(z)?).ln());
    }
    Prior::fit(&la, &lk, &tr.res, cfg.window == TrainWindow::Ladder)
}

/// The network's inputs and the prior's amplitudes at every datum of `d`.
fn features(d: &Data, f: &ResidualField) -> Result<(Vec<f64>, Vec<[f64; 4]>)> {
    let mut xs = Vec::new();
    let mut amp = Vec::new();
    for (z, &h) in d.z.iter().zip(&d.h) {
        xs.extend(f.inputs_f64(z, h)?);
        amp.push(f.amplitudes_f64(z, h)?);
    }
    Ok((xs, amp))
}

/// The distillation objective on the training data: targets in prior units, the network's
/// inputs, and the offsets of the exponential's nonlinearity.
struct Distil<'a> {
    base: &'a J2<f64>,
    tr: &'a Data,
    xs: Vec<f64>,
    amp: Vec<[f64; 4]>,
    target0: Vec<[f64; 4]>,
    ni: usize,
}

impl Distil<'_> {
    /// The offsets of the exponential's nonlinearity, from the exact model with `field`.
    fn refresh_offsets(&self, field: &ResidualField) -> Result<(J2<f64>, Vec<[f64; 4]>)> {
        let m = with_field(self.base, Arc::new(field.clone_shallow()));
        let ex = exact(&m, &self.tr.z, &self.tr.h)?;
        let o = offsets(field, &ex, &self.tr.u_base, &self.tr.z, &self.amp, &self.xs);
        Ok((m, o))
    }

    /// The batch `idx`'s mean squared error against the offset targets, and its gradient.
    fn grad(&self, net: &Mlp, idx: &[usize], offs: &[[f64; 4]]) -> (f64, Vec<f64>) {
        let ni = self.ni;
        let bx: Vec<f64> = idx
            .iter()
            .flat_map(|&i| self.xs[i * ni..(i + 1) * ni].to_vec())
            .collect();
        let nb = idx.len() as f64;
        net.loss_grad(&bx, |j, o, d| {
            let i = idx[j];
            let mut l = 0.0;
            for k in 0..4 {
                let e = o[k] - (self.target0[i][k] - offs[i][k]);
                l += e * e;
                d[k] = 2.0 * e / nb;
            }
            l / nb
        })
    }
}

/// The secular stage: distillation plus the panels' squared secular errors (linearised
/// between refreshes). Returns the last step's total loss (`None` without steps); `offs` is
/// kept current.
#[allow(clippy::too_many_arguments)]
fn secular_stage(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &TrainConfig,
    panel: &Panel,
    field: &mut ResidualField,
    d: &Distil<'_>,
    batches: &mut Batches,
    offs: &mut Vec<[f64; 4]>,
    progress: &(dyn Fn(&str, usize, usize, f64) + Sync),
) -> Result<Option<f64>> {
    // the panels: the training window's, or for the network trained across windows one
    // per window of its ladder (a secular-aware objective defined across window lengths)
    let panels: Vec<Panel> = match cfg.window {
        TrainWindow::Ladder => LADDER_PANELS
            .iter()
            .map(|&k| {
                Panel::new(
                    sys,
                    PANEL_FRAC,
                    cfg.sec_panel,
                    |z| match k {
                        None => Ok(sys.t_isco),
                        Some(k) => Ok(k * t_orb(z)?),
                    },
                    |z, h| w_true(law, z, h),
                )
            })
            .collect::<Result<_>>()?,
        _ => vec![panel.clone()],
    };
    let sec: Vec<SecPanel> = panels
        .into_iter()
        .map(|p| SecPanel::new(p, field))
        .collect::<Result<_>>()?;
    let mut b = vec![(0.0, 0.0); sec.len()];
    let mut opt = Adam::new(field.net.params().len());
    let sched = Schedule {
        lr0: cfg.sec_lr0,
        lr_min: cfg.lr_min,
        steps: cfg.sec_steps,
        warmup: 50.min(cfg.sec_steps / 10),
    };
    let refresh = (cfg.sec_steps / cfg.rounds).max(1);
    let s2 = cfg.sec_scale * cfg.sec_scale;
    let mut last = None;
    for step in 0..cfg.sec_steps {
        if step % refresh == 0 {
            let m = with_field(d.base, Arc::new(field.clone_shallow()));
            for (sp, bp) in sec.iter().zip(b.iter_mut()) {
                let u = exact(&m, &sp.p.z, &sp.p.h)?;
                let (pe, pl) = sp.p.predicted(&u);
                let (le, ll) = sp.lin(&field.net);
                *bp = (pe - le, pl - ll);
            }
            if step > 0 {
                *offs = d.refresh_offsets(field)?.1;
            }
        }
        let idx = batches.next_batch().to_vec();
        let (l, mut g) = d.grad(&field.net, &idx, offs);
        let mut total = l;
        for (sp, bp) in sec.iter().zip(&b) {
            let (le, ll) = sp.lin(&field.net);
            let (pe, pl) = (bp.0 + le, bp.1 + ll);
            let (_, gs) = field.net.loss_grad(&sp.xs, |i, _o, d| {
                for k in 0..4 {
                    d[k] = 2.0 * (pe * sp.ge[i][k] + pl * sp.gl[i][k]) / s2;
                }
                0.0
            });
            for (a, b) in g.iter_mut().zip(&gs) {
                *a += b;
            }
            total += (pe * pe + pl * pl) / s2;
        }
        last = Some(total);
        opt.step(field.net.params_mut(), &g, sched.lr(step));
        if step % 500 == 0 {
            progress("secular", step, cfg.sec_steps, total);
        }
    }
    Ok(last)
}

/// The weight file's extra values: the prior, the input box, the window input's range (lo
/// == hi == 0 without one) and the validation losses.
fn extra_values(prior: &Prior, input: &InputBox, report: &TrainReport) -> Vec<f64> {
    let mut extra = prior.to_vec();
    extra.extend_from_slice(&[
        input.lo[0],
        input.lo[1],
        input.lo[2],
        input.hi[0],
        input.hi[1],
        input.hi[2],
    ]);
    let (ka, kb) = input.lnk.unwrap_or((0.0, 0.0));
    extra.extend_from_slice(&[ka, kb]);
    extra.extend_from_slice(&[report.val_loss_off, report.val_loss]);
    extra
}

/// Train the network of `cfg`. `progress(stage, step, steps, loss)` is called now and then.
pub fn train(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &TrainConfig,
    progress: &(dyn Fn(&str, usize, usize, f64) + Sync),
) -> Result<(Weights, TrainReport)> {
    train_observed(sys, law, cfg, progress, 0, &mut |_| Ok(()))
}

/// A snapshot of a distillation run (issue 34.3: the chained error of every checkpoint).
pub struct Checkpoint {
    /// Distillation steps taken.
    pub step: usize,
    /// The map with the network as it is at this step (no projection).
    pub map: J2<f64>,
    /// The secular panel's predicted accumulated phase `(dphi_E, dphi_L)` of that map.
    pub secular: (f64, f64),
    /// Its held-out own-exponential loss (the pointwise error).
    pub val_loss: f64,
}

/// [`train`], handing a [`Checkpoint`] to `observe` after every `every` distillation steps
/// (none for `every = 0`). Observing changes nothing: the weights are the same bits.
pub fn train_observed(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &TrainConfig,
    progress: &(dyn Fn(&str, usize, usize, f64) + Sync),
    every: usize,
    observe: &mut dyn FnMut(Checkpoint) -> Result<()>,
) -> Result<(Weights, TrainReport)> {
    let t0 = Instant::now();
    if cfg.n_train < cfg.batch || cfg.batch == 0 || cfg.rounds == 0 || cfg.steps < cfg.rounds {
        return Err(Error::domain(
            "training",
            format!("{cfg:?}"),
            "need n_train >= batch > 0 and steps >= rounds > 0",
        ));
    }
    let base = cfg.base_map(law)?;
    progress("data", 0, 1, 0.0);
    let (tr, va) = train_data(sys, law, cfg, &base)?;
    let data_s = t0.elapsed().as_secs_f64();

    let prior = amplitude_prior(&tr, cfg)?;
    let input = InputBox {
        lo: cfg.annulus.lo(),
        hi: cfg.annulus.hi(),
        lnk: cfg.lnk_box(sys),
    };
    let mut field = ResidualField {
        net: Mlp::glorot(&cfg.sizes(), cfg.seed, true)?,
        input,
        prior,
    };
    let (xs, amp) = features(&tr, &field)?;
    let (_, amp_va) = features(&va, &field)?;
    let target0: Vec<[f64; 4]> = (0..tr.z.len())
        .map(|i| {
            let mut y = [0.0; 4];
            for k in 0..4 {
                y[k] = tr.res[i][k] / amp[i][k];
            }
            y
        })
        .collect();
    let distil = Distil {
        base: &base,
        tr: &tr,
        ni: field.net.n_in(),
        xs,
        amp,
        target0,
    };
    let mut offs = vec![[0.0f64; 4]; tr.z.len()];
    let mut report = TrainReport {
        file: cfg.file_name(),
        seed: cfg.seed,
        data_s,
        prior: prior.to_vec(),
        ..Default::default()
    };
    report.val_loss_off = own_loss(&base, &va, &amp_va)?;

    // the secular panel (exact targets), for the diagnostic of every run
    let panel = Panel::new(
        sys,
        PANEL_FRAC,
        cfg.sec_panel,
        |z| match cfg.window {
            TrainWindow::Isco => Ok(sys.t_isco),
            _ => t_orb(z),
        },
        |z, h| w_true(law, z, h),
    )?;
    let panel_pred = |m: &J2<f64>| -> Result<(f64, f64)> {
        let u = exact(m, &panel.z, &panel.h)?;
        Ok(panel.predicted(&u))
    };
    report.secular_off = panel_pred(&base)?;

    let mut opt = Adam::new(field.net.params().len());
    let sched = Schedule {
        lr0: cfg.lr0,
        lr_min: cfg.lr_min,
        steps: cfg.steps,
        warmup: 100.min(cfg.steps / 10),
    };
    let mut batches = Batches::new(
        tr.z.len(),
        cfg.batch,
        cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    let per_round = cfg.steps / cfg.rounds;
    let mut last = 0.0;
    for step in 0..cfg.steps {
        if step > 0 && step % per_round == 0 && step / per_round < cfg.rounds {
            offs = distil.refresh_offsets(&field)?.1;
        }
        let idx = batches.next_batch().to_vec();
        let (l, g) = distil.grad(&field.net, &idx, &offs);
        last = l;
        opt.step(field.net.params_mut(), &g, sched.lr(step));
        if step % 500 == 0 {
            progress("distil", step, cfg.steps, l);
        }
        if every > 0 && (step + 1) % every == 0 {
            let m = with_field(&base, Arc::new(field.clone_shallow()));
            observe(Checkpoint {
                step: step + 1,
                secular: panel_pred(&m)?,
                val_loss: own_loss(&m, &va, &amp_va)?,
                map: m,
            })?;
        }
    }
    report.train_loss = last;
    let (m, o) = distil.refresh_offsets(&field)?;
    offs = o;
    report.nonlinearity = offs
        .iter()
        .flat_map(|c| c.iter())
        .fold(0.0f64, |a, b| a.max(b.abs()));
    report.secular_plain = panel_pred(&m)?;

    if cfg.secular {
        if let Some(l) = secular_stage(
            sys,
            law,
            cfg,
            &panel,
            &mut field,
            &distil,
            &mut batches,
            &mut offs,
            progress,
        )? {
            report.train_loss = l;
        }
        let m = with_field(&base, Arc::new(field.clone_shallow()));
        report.secular_tuned = Some(panel_pred(&m)?);
    }
    let m = with_field(&base, Arc::new(field.clone_shallow()));
    report.val_loss = own_loss(&m, &va, &amp_va)?;
    report.wall_s = t0.elapsed().as_secs_f64();
    let extra = extra_values(&prior, &input, &report);
    Ok((
        Weights {
            key: cfg.key(sys, law),
            net: field.net,
            extra,
        },
        report,
    ))
}

impl ResidualField {
    /// A copy (the network is small).
    pub fn clone_shallow(&self) -> ResidualField {
        ResidualField {
            net: self.net.clone(),
            input: self.input,
            prior: self.prior,
        }
    }

    /// Rebuild from a weight file's network and side values (see [`train`]).
    pub fn from_weights(w: &Weights) -> Result<ResidualField> {
        let e = &w.extra;
        if e.len() != 26 {
            return Err(Error::msg(format!(
                "weights: expected 26 side values, found {}",
                e.len()
            )));
        }
        let prior = Prior::from_slice(&e[..16])?;
        let lnk = if e[22] == 0.0 && e[23] == 0.0 {
            None
        } else {
            Some((e[22], e[23]))
        };
        Ok(ResidualField {
            net: w.net.clone(),
            input: InputBox {
                lo: [e[16], e[17], e[18]],
                hi: [e[19], e[20], e[21]],
                lnk,
            },
            prior,
        })
    }
}
