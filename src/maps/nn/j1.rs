//! SINFONIA-J1: the Taylor-5 tower plus a learned remainder (paper Sec. 3.1, SPEC 4),
//! `Phi_theta(u, h) = T5(u, h) + A(u, h) R(u) rho_theta(x(u))`, with the amplitude prior
//! `A = h^6 |f_6(u)| / 720 = h^6 |z_6(u)|` (the size of the first omitted Taylor term, so the
//! network emits an O(1) shape and the learned term enters at h^6: `Phi(u, 0) = u` and order
//! confinement hold for any weights), `R(u)` the state's (r-hat, theta-hat) frame, `rho` a
//! 3x64 tanh network of the rotational invariants (no time input: the prior carries h).
//!
//! Two objectives, both from the force law only (states of the J2K annulus, `h` log-uniform
//! in `[T_isco/4, T_isco]`):
//! - `obj=ode`, unsupervised: the map's own ODE residual `|d/dh Phi - f(Phi)|^2 / (6 h^5
//!   |z_6|)^2`, with `d/dh Phi = T5'(h) + A'(h) R rho` (exact: rho does not depend on h) and
//!   the gradient through `f(Phi)` by its Jacobian from dual numbers;
//! - `obj=distill`: `|(Phi_true_h(u) - Phi(u, h)) / A|^2`, the truth a Taylor-20 solve.
//!
//! The shell projection (`+proj`) is applied at deployment only, with flux targets on the
//! learned map's own arc (`arc=own`, the default, as the paper writes it) or on the Taylor-5
//! arc (`arc=t5`, as `j1-taylor5+proj`). `h=isco` trains on T_isco windows only (the
//! deployment window). Generic over [`Real`] (fits differentiate through it).
//! Ids: `nn-j1-rem:obj=ode|distill[,arc=own|t5][,h=isco][,seed=N][+proj]` at `@isco`.

use super::field::{frame, from_frame, InputBox};
use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::j1::{
    arc_targets, coeffs, project_on_arc, target_nodes, taylor_flow, TaylorCoeffs,
};
use crate::maps::j2k::{draw_states, Annulus};
use crate::maps::registry::{ArmContext, ArmFamily, FitArm};
use crate::maps::WindowMap;
use crate::nn::{weights::Weights, Adam, Batches, Mlp, Schedule};
use crate::physics::projection::project_delta;
use crate::physics::real::{val, Dual64, Real};
use crate::physics::system::{Drag, ForceLaw, State, System};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

pub const CODE_VERSION: &str = "nn-j1-v1";
/// Seed of the training states and windows (shared by every network seed).
pub const DATA_SEED: u64 = 20_261_218;

/// The training objective.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Objective {
    /// The map's own ODE residual (no teacher).
    Ode,
    /// Distillation onto the exact one-window endpoint.
    Distill,
}

/// A training configuration (every field in the key).
#[derive(Clone, Debug, PartialEq)]
pub struct J1NnConfig {
    pub obj: Objective,
    pub seed: u64,
    pub n_train: usize,
    pub steps: usize,
    pub batch: usize,
    pub lr0: f64,
    pub lr_min: f64,
    pub hidden: Vec<usize>,
    pub annulus: Annulus,
    /// Training windows log-uniform in `[h_lo_frac T_isco, T_isco]` (the paper's: 1/4;
    /// 1: every window T_isco, the deployment window; issue 34's controlled experiment).
    pub h_lo_frac: f64,
}

impl J1NnConfig {
    /// Defaults: 8,192 states, 20,000 Adam steps (the paper's), batch 256, cosine 1e-3 ->
    /// 1e-6, 3x64 tanh.
    pub fn new(obj: Objective, seed: u64) -> Self {
        J1NnConfig {
            obj,
            seed,
            n_train: 8192,
            steps: 20_000,
            batch: 256,
            lr0: 1e-3,
            lr_min: 1e-6,
            hidden: vec![64, 64, 64],
            annulus: Annulus::default(),
            h_lo_frac: 0.25,
        }
    }
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = vec![3];
        s.extend_from_slice(&self.hidden);
        s.push(4);
        s
    }
    pub fn file_name(&self) -> String {
        let o = match self.obj {
            Objective::Ode => "ode",
            Objective::Distill => "distill",
        };
        // the paper's training windows keep the shipped name; T_isco-only windows are named
        let h = if self.h_lo_frac == 0.25 {
            String::new()
        } else if self.h_lo_frac == 1.0 {
            "-hisco".to_string()
        } else {
            format!("-h{:e}", self.h_lo_frac)
        };
        format!("nn-j1-rem-{o}{h}-isco-s{}.bin", self.seed)
    }
    pub fn key(&self, sys: &System, law: &ForceLaw<f64>) -> String {
        let a = &self.annulus;
        // the shipped files' spelling for the default range
        let h = if self.h_lo_frac == 0.25 {
            "t_isco/4".to_string()
        } else {
            format!("{:e}t_isco", self.h_lo_frac)
        };
        format!(
            "{CODE_VERSION};obj={:?};seed={};sizes={:?};n={};steps={};batch={};lr={:e}->{:e};data_seed={DATA_SEED};h=[{h},t_isco];truth=taylor20x2;annulus={:e},{:e},{:e},{:e};sys=nu{:e},r0{:e};law={law:?}",
            self.obj, self.seed, self.sizes(), self.n_train, self.steps, self.batch, self.lr0, self.lr_min,
            a.r_lo, a.r_hi, a.pr_half, a.pt_half, sys.nu, sys.r0
        )
    }
}

/// The Taylor-5 part, the order-6 coefficient norm `|z_6|` and the frame of `u`.
struct Tower<T: Real> {
    t5: TaylorCoeffs<T>,
    z6: T,
    qh: [T; 2],
    th: [T; 2],
}

fn tower<T: Real>(law: &ForceLaw<T>, u: &[T; 4]) -> Result<Tower<T>> {
    let mut tc = coeffs(law, u, 6)?;
    let z6 = (0..4)
        .map(|i| tc.c[i][6] * tc.c[i][6])
        .fold(T::zero(), |a, b| a + b)
        .sqrt();
    for i in 0..4 {
        tc.c[i][6] = T::zero();
    }
    tc.order = 5;
    let (qh, th, ..) = frame(u);
    Ok(Tower { t5: tc, z6, qh, th })
}

/// `dT5/dh` at h.
fn t5_rate<T: Real>(tc: &TaylorCoeffs<T>, h: T) -> [T; 4] {
    let mut out = [T::zero(); 4];
    for i in 0..4 {
        let mut acc = T::zero();
        for k in (1..=5).rev() {
            acc = acc * h + tc.c[i][k] * (k as f64);
        }
        out[i] = acc;
    }
    out
}

/// The learned J1 map over scalar `T`.
#[derive(Clone, Debug)]
pub struct NnJ1<T: Real = f64> {
    pub id: String,
    pub law: ForceLaw<T>,
    pub net: Arc<Mlp>,
    pub input: InputBox,
    pub proj: bool,
    /// With the projection: flux targets on the learned map's own arc
    /// `s -> T5(s) + s^6 |z_6| R rho` (the paper's "the map's own window arc"; `arc=own`, the
    /// default since issue 34: 2.7x better chained, `examples/j1_windows.rs`), else on the
    /// Taylor-5 arc (`arc=t5`).
    pub own_arc: bool,
}

impl<T: Real> NnJ1<T> {
    /// The learned remainder's h^6 coefficient vector `|z_6| R rho(u)` (the network does not
    /// read h) and the Taylor-5 coefficients.
    fn parts(&self, u: &[T; 4]) -> Result<([T; 4], TaylorCoeffs<T>)> {
        let tw = tower(&self.law, u)?;
        let mut o = [T::zero(); 4];
        self.net.forward(&self.input.invariants(u).0, &mut o);
        let f = [o[0] * tw.z6, o[1] * tw.z6, o[2] * tw.z6, o[3] * tw.z6];
        Ok((from_frame(&tw.qh, &tw.th, &f), tw.t5))
    }

    /// `Phi_theta(u, h)` before any projection, and the Taylor-5 coefficients.
    fn endpoint(&self, u: &[T; 4], h: T) -> Result<([T; 4], TaylorCoeffs<T>)> {
        let tw = tower(&self.law, u)?;
        let mut o = [T::zero(); 4];
        self.net.forward(&self.input.invariants(u).0, &mut o);
        let h2 = h * h;
        let a = h2 * h2 * h2 * tw.z6;
        let f = [o[0] * a, o[1] * a, o[2] * a, o[3] * a];
        let d = from_frame(&tw.qh, &tw.th, &f);
        let w = tw.t5.eval(h);
        Ok(([w[0] + d[0], w[1] + d[1], w[2] + d[2], w[3] + d[3]], tw.t5))
    }
}

impl<T: Real> WindowMap<T> for NnJ1<T> {
    fn id(&self) -> String {
        self.id.clone()
    }
    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        if !val(h).is_finite() {
            return Err(Error::domain("h", val(h), "window length must be finite"));
        }
        if self.proj && self.own_arc {
            // one tower and one network evaluation give both the endpoint and the arc
            let (c, t5) = self.parts(z)?;
            let arc = |s: T| {
                let s2 = s * s;
                let s6 = s2 * s2 * s2;
                let b = t5.eval(s);
                [
                    b[0] + s6 * c[0],
                    b[1] + s6 * c[1],
                    b[2] + s6 * c[2],
                    b[3] + s6 * c[3],
                ]
            };
            let (de, dl) = arc_targets(&self.law, arc, h, target_nodes(val(h)));
            return project_delta(z, de, dl, &arc(h));
        }
        let (w, t5) = self.endpoint(z, h)?;
        if !self.proj {
            return Ok(w);
        }
        project_on_arc(&self.law, z, &t5, &w, h)
    }
}

/// A training run's measurements.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct J1NnReport {
    pub file: String,
    pub seed: u64,
    pub wall_s: f64,
    /// Held-out (1,024 states) one-window error relative to the Taylor-5 remainder,
    /// `|Phi_true - Phi| / |Phi_true - T5|` (network off: 1).
    pub val_rel_error: f64,
}

/// One state's loss under the objective `obj` at network outputs `o` (the remainder's four
/// frame amplitudes) and its gradient in `o`: the distillation's squared one-window error
/// against the truth, or the ODE objective's squared rate residual, both in the units of the
/// remainder's amplitude.
fn remainder_loss(
    obj: Objective,
    law: &ForceLaw<f64>,
    lawd: &ForceLaw<Dual64>,
    tw: &Tower<f64>,
    h: f64,
    truth: &State,
    o: &[f64; 4],
) -> (f64, [f64; 4]) {
    let h5 = h.powi(5);
    let a = h5 * h * tw.z6;
    // the remainder's frame directions at full amplitude
    let dirs: Vec<[f64; 4]> = (0..4)
        .map(|k| {
            let mut f = [0.0; 4];
            f[k] = 1.0;
            from_frame(&tw.qh, &tw.th, &f)
        })
        .collect();
    let mut w = tw.t5.eval(h);
    for k in 0..4 {
        for m in 0..4 {
            w[m] += a * o[k] * dirs[k][m];
        }
    }
    let mut d = [0.0; 4];
    match obj {
        Objective::Distill => {
            let mut l = 0.0;
            let mut e = [0.0; 4];
            for m in 0..4 {
                e[m] = (w[m] - truth[m]) / a;
                l += e[m] * e[m];
            }
            for k in 0..4 {
                d[k] = 2.0 * (0..4).map(|m| e[m] * dirs[k][m]).sum::<f64>();
            }
            (l, d)
        }
        Objective::Ode => {
            let ap = 6.0 * h5 * tw.z6;
            let rate = t5_rate(&tw.t5, h);
            // f(w) and its Jacobian columns by dual numbers
            let fw = law.rhs(&w);
            let jac: Vec<[f64; 4]> = (0..4)
                .map(|k| {
                    let wd: [Dual64; 4] =
                        std::array::from_fn(|m| Dual64::new(w[m], a * dirs[k][m]));
                    let fd = lawd.rhs(&wd);
                    std::array::from_fn(|m| fd[m].eps)
                })
                .collect();
            let mut r = [0.0; 4];
            for m in 0..4 {
                let mut s = rate[m] - fw[m];
                for k in 0..4 {
                    s += ap * o[k] * dirs[k][m];
                }
                r[m] = s / ap;
            }
            let l: f64 = r.iter().map(|x| x * x).sum();
            for k in 0..4 {
                // d r / d o_k = dirs_k - Df(w) (A dirs_k) / A'
                let s: f64 = (0..4).map(|m| r[m] * (dirs[k][m] - jac[k][m] / ap)).sum();
                d[k] = 2.0 * s;
            }
            (l, d)
        }
    }
}

/// Train one learned J1 remainder.
pub fn train(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &J1NnConfig,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<(Weights, J1NnReport)> {
    let t0 = Instant::now();
    if cfg.seed == 0
        || cfg.batch == 0
        || cfg.steps == 0
        || cfg.n_train < cfg.batch
        || !(cfg.h_lo_frac > 0.0 && cfg.h_lo_frac <= 1.0)
    {
        return Err(Error::domain(
            "training",
            format!("{cfg:?}"),
            "need seed >= 1, n_train >= batch > 0, steps > 0, h_lo_frac in (0, 1]",
        ));
    }
    let n_val = 1024;
    let states = draw_states(&cfg.annulus, cfg.n_train + n_val, DATA_SEED);
    let mut rng = ChaCha8Rng::seed_from_u64(DATA_SEED ^ 0x11);
    let hs: Vec<f64> = (0..states.len())
        .map(|_| sys.t_isco * cfg.h_lo_frac.powf(rng.random::<f64>()))
        .collect();
    let input = InputBox {
        lo: cfg.annulus.lo(),
        hi: cfg.annulus.hi(),
        lnk: None,
    };
    let towers = states
        .iter()
        .map(|z| tower(law, z))
        .collect::<Result<Vec<_>>>()?;
    let truth: Vec<State> = states
        .par_iter()
        .zip(&hs)
        .map(|(z, &h)| taylor_flow(law, z, h, 20, 2))
        .collect::<Result<_>>()?;
    let xs: Vec<f64> = states
        .iter()
        .flat_map(|z| input.invariants(z).0.to_vec())
        .collect();
    let mut net = Mlp::glorot(&cfg.sizes(), cfg.seed, true)?;
    let mut opt = Adam::new(net.params().len());
    let sched = Schedule {
        lr0: cfg.lr0,
        lr_min: cfg.lr_min,
        steps: cfg.steps,
        warmup: 100.min(cfg.steps / 10),
    };
    let mut batches = Batches::new(
        cfg.n_train,
        cfg.batch,
        cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x71,
    );
    let lawd: ForceLaw<Dual64> = law.lift();
    for step in 0..cfg.steps {
        let idx = batches.next_batch();
        let bx: Vec<f64> = idx
            .iter()
            .flat_map(|&i| xs[i * 3..i * 3 + 3].to_vec())
            .collect();
        let nb = cfg.batch as f64;
        let (l, g) = net.loss_grad(&bx, |j, o, d| {
            let i = idx[j];
            let o4 = [o[0], o[1], o[2], o[3]];
            let (l, dl) = remainder_loss(cfg.obj, law, &lawd, &towers[i], hs[i], &truth[i], &o4);
            for k in 0..4 {
                d[k] = dl[k] / nb;
            }
            l / nb
        });
        opt.step(net.params_mut(), &g, sched.lr(step));
        if step % 2000 == 0 {
            progress(step, cfg.steps, l);
        }
    }
    // held-out one-window error relative to the Taylor-5 remainder
    let m = NnJ1 {
        id: String::new(),
        law: *law,
        net: Arc::new(net.clone()),
        input,
        proj: false,
        own_arc: false,
    };
    let (mut num, mut den) = (0.0, 0.0);
    for i in cfg.n_train..states.len() {
        let (w, t5) = m.endpoint(&states[i], hs[i])?;
        let w5 = t5.eval(hs[i]);
        for k in 0..4 {
            num += (w[k] - truth[i][k]).powi(2);
            den += (w5[k] - truth[i][k]).powi(2);
        }
    }
    let report = J1NnReport {
        file: cfg.file_name(),
        seed: cfg.seed,
        wall_s: t0.elapsed().as_secs_f64(),
        val_rel_error: (num / den).sqrt(),
    };
    let mut extra = input.lo.to_vec();
    extra.extend_from_slice(&input.hi);
    extra.push(report.val_rel_error);
    Ok((
        Weights {
            key: cfg.key(sys, law),
            net,
            extra,
        },
        report,
    ))
}

/// A parsed id.
#[derive(Clone, Debug, PartialEq)]
pub struct NnJ1Id {
    pub cfg: J1NnConfig,
    pub proj: bool,
    /// The projection's flux targets on the learned map's own arc (`arc=own`, the default)
    /// or on the Taylor-5 arc (`arc=t5`, the row before issue 34).
    pub own_arc: bool,
}

impl NnJ1Id {
    pub fn parse(id: &str, sys: &System, rule: &WindowRule) -> Result<NnJ1Id> {
        let (stem, opts, proj) = super::id_parts(id);
        if stem != "nn-j1-rem" {
            return Err(Error::domain(
                "arm",
                id,
                &format!("unknown learned J1 arm; known: {}", NnJ1::IDS),
            ));
        }
        let mut obj = None;
        let mut seed = 1;
        let mut own_arc = true;
        let mut h_lo_frac = 0.25;
        for o in opts {
            match o.split_once('=') {
                Some(("obj", "ode")) => obj = Some(Objective::Ode),
                Some(("obj", "distill")) => obj = Some(Objective::Distill),
                Some(("seed", s)) => seed = super::seed_option(s, o, id)?,
                Some(("arc", "own")) => own_arc = true,
                Some(("arc", "t5")) => own_arc = false,
                Some(("h", "isco")) => h_lo_frac = 1.0,
                _ => {
                    return Err(Error::domain(
                        "arm option",
                        format!("{o:?} in {id:?}"),
                        "options are obj=ode|distill, arc=own|t5 (the projection's flux targets), h=isco (trained on T_isco windows only) and seed=N",
                    ))
                }
            }
        }
        let obj =
            obj.ok_or_else(|| Error::domain("arm", id, "nn-j1-rem needs obj=ode or obj=distill"))?;
        super::require_isco(id, sys, rule, "the learned J1 remainder")?;
        let mut cfg = J1NnConfig::new(obj, seed);
        cfg.h_lo_frac = h_lo_frac;
        Ok(NnJ1Id { cfg, proj, own_arc })
    }

    pub fn network_off(&self) -> String {
        if self.proj {
            "j1-taylor5+proj".into()
        } else {
            "j1-taylor5".into()
        }
    }
}

impl NnJ1<f64> {
    pub fn from_id(id: &str, sys: &System, law: &ForceLaw<f64>, rule: &WindowRule) -> Result<NnJ1> {
        let nn = NnJ1Id::parse(id, sys, rule)?;
        let w = super::load_named(&nn.cfg.file_name(), &nn.cfg.key(sys, law))?;
        if w.extra.len() != 7 {
            return Err(Error::msg(format!(
                "{}: expected 7 side values",
                nn.cfg.file_name()
            )));
        }
        let e = &w.extra;
        Ok(NnJ1 {
            id: id.to_string(),
            law: *law,
            net: Arc::new(w.net.clone()),
            input: InputBox {
                lo: [e[0], e[1], e[2]],
                hi: [e[3], e[4], e[5]],
                lnk: None,
            },
            proj: nn.proj,
            own_arc: nn.own_arc,
        })
    }
}

impl ArmFamily for NnJ1<f64> {
    const PREFIX: &'static str = "nn-j1";
    const IDS: &'static str = "nn-j1-rem:obj=ode|distill[,arc=own|t5][,h=isco][+proj]";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        NnJ1::from_id(id, cx.sys, cx.law, cx.rule)
    }
}

impl FitArm for NnJ1<f64> {
    type Lifted<T: Real> = NnJ1<T>;
    fn law(&self) -> ForceLaw<f64> {
        self.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<NnJ1<T>> {
        let mut law: ForceLaw<T> = self.law.lift();
        law.drag = drag.or(law.drag);
        if let Some(e) = eps {
            law.eps = e;
        }
        Ok(NnJ1 {
            id: self.id.clone(),
            law,
            net: self.net.clone(),
            input: self.input,
            proj: self.proj,
            own_arc: self.own_arc,
        })
    }
}
