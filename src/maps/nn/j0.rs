//! SINFONIA-J0: a symplectic neural flow on Galley's doubled phase space (paper Sec. 3.4,
//! SPEC 4). The physical state is lifted onto the physical-limit (PL) surface of the 8-dim
//! doubled space ([`doubled`]), advanced by a composition of
//! gradient modules ([`SympNet`]: exact time-`h` flows of learned separable Hamiltonians, so
//! symplectic on the doubled space for any weights), and the PL `(q+, p+)` is taken only
//! after the map. Two variants:
//! - `nn-j0` (plain): `Phi_theta(h)` must represent the whole doubled field, Kepler included;
//! - `nn-j0-ip` (interaction picture): `Phi_cons_h o W_theta(h)`, the exact Kepler flow of each
//!   copy built in, the network only the near-identity factor `W` (module amplitude
//!   `amp = 16 eps`, so its weights are O(1)).
//!
//! Training (no teacher, no trajectory): the physics residual at collocation points near the
//! PL surface (states of the J2K annulus, each copy displaced by a seeded offset of size
//! `1e-3` in every coordinate, so `Q- != 0`), each step at fresh times `t` uniform in
//! `(0, T_isco]`: plain `r = d/dt Phi - f_doubled(Phi)`; IP `r = (d/dt W - g(t, W)) / amp`
//! with `g` the interaction-picture field (`d/dt Phi - f(Phi) = DPhi_cons_t (d/dt W - g)`: the
//! same residual in the window's starting frame, divided by the perturbation scale). Huber
//! loss (delta 1 on the scaled residual), Adam with a cosine schedule. `d/dt Phi` is the
//! map's exact time derivative (tangent through every module); the gradient of the loss
//! goes through `f(Phi)` by its Jacobian (8-lane dual numbers through the doubled field, and
//! through the Kepler pull-back for IP).
//!
//! Deployment in a fit (`sinfonia fit`): the network carries the vacuum law it was trained
//! on; a trial drag (and a change of the radiation-reaction coupling) enters by a Strang
//! splitting, a half kick `v += (h/2) a_trial(z)` before and after the learned window
//! (second order in `h`; the kick's own error is `O(h^3 |a_trial| |Df|)`, below the trial
//! force's effect per window by `(h/T_orb)^2`). Network off (`:off`): the plain map is the
//! identity, the IP map the Kepler flow.
//!
//! Ids: `nn-j0[:seed=N|off]`, `nn-j0-ip[:seed=N|off]`, both at `@isco`.

use super::id_parts;
use crate::error::{Error, Result};
use crate::maps::chain::WindowRule;
use crate::maps::j1::taylor_flow;
use crate::maps::j2k::{draw_states, Annulus};
use crate::maps::registry::{ArmContext, ArmFamily, FitArm};
use crate::maps::WindowMap;
use crate::nn::weights::SympWeights;
use crate::nn::{Adam, Batches, Schedule, SympNet};
use crate::physics::doubled::{self, Doubled};
use crate::physics::real::{val, DualSVec64, Real};
use crate::physics::system::{Drag, ForceLaw, State, System};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

pub const CODE_VERSION: &str = "nn-j0-v1";
/// Seed of the collocation states and their offsets (shared by every network seed).
pub const DATA_SEED: u64 = 20_261_220;
/// Size of the collocation points' offsets off the PL surface.
pub const OFF_PL: f64 = 1e-3;
/// Huber threshold on the scaled residual.
pub const HUBER: f64 = 1.0;
/// The IP modules' amplitude in units of the radiation-reaction coupling.
pub const IP_AMP: f64 = 16.0;
/// The windows of the held-out one-window error study, in units of T_isco.
pub const H_STUDY: [f64; 4] = [0.125, 0.25, 0.5, 1.0];

/// The two variants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    Plain,
    Ip,
}

impl Variant {
    pub fn stem(self) -> &'static str {
        match self {
            Variant::Plain => "nn-j0",
            Variant::Ip => "nn-j0-ip",
        }
    }
}

/// A training configuration (every field in the key).
#[derive(Clone, Debug, PartialEq)]
pub struct J0Config {
    pub variant: Variant,
    pub seed: u64,
    pub n_train: usize,
    pub steps: usize,
    pub batch: usize,
    pub lr0: f64,
    pub lr_min: f64,
    pub width: usize,
    pub layers: usize,
    pub annulus: Annulus,
}

impl J0Config {
    /// Defaults: 4,096 collocation states, 20,000 Adam steps of 256 points, cosine 3e-2 ->
    /// 1e-6 (3e-2 against 3e-3 and 1e-2: the held-out residual at 3,000 steps fell from
    /// 7.3e-2 / 0.26 (plain / IP) to 4.3e-2 / 0.13; 1e-1 gained nothing more), 8 modules of
    /// width 32 (1,792 weights; width 64 or 16 modules did not help at 3,000 steps).
    pub fn new(variant: Variant, seed: u64) -> Self {
        J0Config {
            variant,
            seed,
            n_train: 4096,
            steps: 20_000,
            batch: 256,
            lr0: 3e-2,
            lr_min: 1e-6,
            width: 32,
            layers: 8,
            annulus: Annulus::default(),
        }
    }
    pub fn file_name(&self) -> String {
        format!("{}-isco-s{}.bin", self.variant.stem(), self.seed)
    }
    pub fn key(&self, sys: &System, law: &ForceLaw<f64>) -> String {
        let a = &self.annulus;
        format!(
            "{CODE_VERSION};variant={:?};seed={};width={};layers={};n={};steps={};batch={};lr={:e}->{:e};data_seed={DATA_SEED};off_pl={OFF_PL:e};huber={HUBER:e};ip_amp={IP_AMP:e};t=(0,t_isco];annulus={:e},{:e},{:e},{:e};sys=nu{:e},r0{:e};law={law:?}",
            self.variant, self.seed, self.width, self.layers, self.n_train, self.steps, self.batch,
            self.lr0, self.lr_min, a.r_lo, a.r_hi, a.pr_half, a.pt_half, sys.nu, sys.r0
        )
    }
    /// The modules' amplitude.
    pub fn amp(&self, law: &ForceLaw<f64>) -> f64 {
        match self.variant {
            Variant::Plain => 1.0,
            Variant::Ip => IP_AMP * law.eps.abs().max(1e-12),
        }
    }
}

/// The learned J0 map over scalar `T`.
#[derive(Clone, Debug)]
pub struct NnJ0<T: Real = f64> {
    pub id: String,
    pub variant: Variant,
    /// `None`: network off.
    pub net: Option<Arc<SympNet>>,
    pub amp: f64,
    /// The vacuum law the network carries.
    pub law: ForceLaw<f64>,
    /// A trial force added by Strang splitting (fits), if any: the kick is the trial law's
    /// acceleration minus the carried law's (both evaluated, so a trial coupling equal to the
    /// carried one still carries its derivative).
    pub kick: Option<(ForceLaw<T>, ForceLaw<T>)>,
}

impl<T: Real> NnJ0<T> {
    /// The learned doubled-space window from a doubled state.
    pub fn doubled_step(&self, c0: &Doubled<T>, h: T) -> Result<Doubled<T>> {
        let mut cc = *c0;
        if let Some(net) = &self.net {
            let (x, p) = cc.split_at_mut(4);
            net.flow(h, self.amp, x, p);
        }
        if self.variant == Variant::Ip {
            cc = doubled::kepler_flow(&cc, h)?.0;
        }
        Ok(cc)
    }

    fn half_kick(&self, z: &mut [T; 4], h: T) {
        if let Some((trial, base)) = &self.kick {
            let (a, b) = (trial.accel(z), base.accel(z));
            z[2] += (a[0] - b[0]) * h * 0.5;
            z[3] += (a[1] - b[1]) * h * 0.5;
        }
    }
}

impl<T: Real> WindowMap<T> for NnJ0<T> {
    fn id(&self) -> String {
        self.id.clone()
    }
    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        if !val(h).is_finite() {
            return Err(Error::domain("h", val(h), "window length must be finite"));
        }
        let mut u = *z;
        self.half_kick(&mut u, h);
        let cc = self.doubled_step(&doubled::lift(&u), h)?;
        let mut w = doubled::physical(&cc);
        self.half_kick(&mut w, h);
        if w.iter().any(|x| !val(*x).is_finite()) {
            return Err(Error::domain(
                "state",
                format!("{:?}", crate::physics::real::vals(&w)),
                &format!("{} left its domain (non-finite endpoint)", self.id),
            ));
        }
        Ok(w)
    }
}

/// A training run's measurements.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct J0Report {
    pub file: String,
    pub seed: u64,
    pub wall_s: f64,
    /// Held-out RMS of the scaled residual at random t (256 PL states).
    pub val_residual: f64,
    /// Held-out RMS one-window error `|z_map - z_true|` at `h = H_STUDY * T_isco`.
    pub one_window: Vec<(f64, f64)>,
    /// Least-squares slope of ln(error) against ln(h).
    pub slope: f64,
    /// The effective field error `error / h` at T_isco.
    pub field_error: f64,
}

/// The residual of one sample: `(loss, d loss / d Phi, d loss / d rate)`.
fn residual(
    cfg: &J0Config,
    law8: &ForceLaw<DualSVec64<8>>,
    amp: f64,
    t: f64,
    out: &[f64],
    rate: &[f64],
) -> Result<(f64, [f64; 8], [f64; 8])> {
    let o: Doubled = std::array::from_fn(|i| out[i]);
    let (fv, jac, scale) = match cfg.variant {
        Variant::Plain => {
            let (v, j) = doubled::jacobian8(|cd| Ok(doubled::field(law8, cd)), &o)?;
            (v, j, 1.0)
        }
        Variant::Ip => {
            let td = DualSVec64::<8>::from(t);
            let (v, j) = doubled::jacobian8(|cd| doubled::ip_field(law8, cd, td), &o)?;
            (v, j, 1.0 / amp)
        }
    };
    let mut l = 0.0;
    let mut psi = [0.0; 8];
    for i in 0..8 {
        let r = (rate[i] - fv[i]) * scale;
        if r.abs() <= HUBER {
            l += 0.5 * r * r;
            psi[i] = r * scale;
        } else {
            l += HUBER * (r.abs() - 0.5 * HUBER);
            psi[i] = HUBER * r.signum() * scale;
        }
    }
    let mut ob = [0.0; 8];
    for j in 0..8 {
        ob[j] = -(0..8).map(|i| psi[i] * jac[i][j]).sum::<f64>();
    }
    Ok((l, ob, psi))
}

/// The collocation point of a state: its PL lift with each coordinate of each copy moved by
/// a seeded offset of size `OFF_PL` (so `q-`, `p-` are nonzero).
fn collocation(z: &State, rng: &mut ChaCha8Rng) -> Doubled {
    let mut cc = doubled::lift(z);
    for x in cc.iter_mut() {
        *x += OFF_PL * (2.0 * rng.random::<f64>() - 1.0);
    }
    cc
}

/// Train one J0 network.
pub fn train(
    sys: &System,
    law: &ForceLaw<f64>,
    cfg: &J0Config,
    progress: &(dyn Fn(usize, usize, f64) + Sync),
) -> Result<(SympWeights, J0Report)> {
    let t0 = Instant::now();
    if cfg.seed == 0 || cfg.batch == 0 || cfg.steps == 0 || cfg.n_train < cfg.batch {
        return Err(Error::domain(
            "training",
            format!("{cfg:?}"),
            "need seed >= 1, n_train >= batch > 0, steps > 0",
        ));
    }
    let n_val = 256;
    let states = draw_states(&cfg.annulus, cfg.n_train + n_val, DATA_SEED);
    let mut rng = ChaCha8Rng::seed_from_u64(DATA_SEED ^ 0x30);
    let pts: Vec<Doubled> = states.iter().map(|z| collocation(z, &mut rng)).collect();
    let amp = cfg.amp(law);
    let h = sys.t_isco;
    let law8: ForceLaw<DualSVec64<8>> = law.lift();
    let mut net = SympNet::random(4, cfg.width, cfg.layers, 0.0, cfg.seed)?;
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
        cfg.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x30,
    );
    let mut trng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x7100);
    let nb = cfg.batch as f64;
    let failed = std::sync::Mutex::new(None::<Error>);
    let batch_loss = |net: &SympNet, idx: &[usize], ts: &[f64]| {
        let flat: Vec<f64> = idx.iter().flat_map(|&i| pts[i].to_vec()).collect();
        net.loss_grad(&flat, ts, amp, |j, out, rate, ob, rb| {
            match residual(cfg, &law8, amp, ts[j], out, rate) {
                Ok((l, o, r)) => {
                    for i in 0..8 {
                        ob[i] = o[i] / nb;
                        rb[i] = r[i] / nb;
                    }
                    l / nb
                }
                Err(e) => {
                    *failed.lock().unwrap() = Some(e);
                    f64::NAN
                }
            }
        })
    };
    for step in 0..cfg.steps {
        let idx = batches.next_batch();
        let ts: Vec<f64> = idx
            .iter()
            .map(|_| h * (1.0 - trng.random::<f64>()))
            .collect();
        let (l, g) = batch_loss(&net, &idx, &ts);
        if !l.is_finite() || g.iter().any(|x| !x.is_finite()) {
            let why = failed
                .lock()
                .unwrap()
                .take()
                .map(|e| e.to_string())
                .unwrap_or_else(|| "non-finite loss".into());
            return Err(Error::msg(format!(
                "{}: training failed at step {step}: {why}",
                cfg.file_name()
            )));
        }
        opt.step(net.params_mut(), &g, sched.lr(step));
        if step % 1000 == 0 {
            progress(step, cfg.steps, l);
        }
    }
    // held-out: the residual on PL states, and the one-window error study
    let vidx: Vec<usize> = (cfg.n_train..states.len()).collect();
    let vts: Vec<f64> = vidx
        .iter()
        .map(|_| h * (1.0 - trng.random::<f64>()))
        .collect();
    let vpts: Vec<f64> = vidx
        .iter()
        .flat_map(|&i| doubled::lift(&states[i]).to_vec())
        .collect();
    let (vl, _) = net.loss_grad(&vpts, &vts, amp, |j, out, rate, _, _| {
        residual(cfg, &law8, amp, vts[j], out, rate)
            .map(|(l, ..)| l)
            .unwrap_or(f64::NAN)
    });
    let map = NnJ0::<f64> {
        id: cfg.variant.stem().into(),
        variant: cfg.variant,
        net: Some(Arc::new(net.clone())),
        amp,
        law: *law,
        kick: None,
    };
    let one_window = one_window_study(&map, law, &states[cfg.n_train..], h)?;
    let slope = log_slope(&one_window);
    let report = J0Report {
        file: cfg.file_name(),
        seed: cfg.seed,
        wall_s: t0.elapsed().as_secs_f64(),
        val_residual: (2.0 * vl / (8.0 * n_val as f64)).sqrt(),
        field_error: one_window.last().map(|&(h, e)| e / h).unwrap_or(f64::NAN),
        one_window,
        slope,
    };
    let mut extra = vec![amp, report.val_residual, report.slope, report.field_error];
    extra.extend(report.one_window.iter().map(|p| p.1));
    Ok((
        SympWeights {
            key: cfg.key(sys, law),
            net,
            extra,
        },
        report,
    ))
}

/// RMS one-window error of `map` over `states` at each `H_STUDY * h` (truth: Taylor-20, two
/// sub-steps).
pub fn one_window_study(
    map: &NnJ0<f64>,
    law: &ForceLaw<f64>,
    states: &[State],
    h: f64,
) -> Result<Vec<(f64, f64)>> {
    H_STUDY
        .iter()
        .map(|&f| {
            let hh = f * h;
            let errs = states
                .par_iter()
                .map(|z| {
                    let w = map.step(z, hh)?;
                    let t = taylor_flow(law, z, hh, 20, 2)?;
                    Ok((0..4).map(|k| (w[k] - t[k]).powi(2)).sum::<f64>())
                })
                .collect::<Result<Vec<f64>>>()?;
            Ok((hh, (errs.iter().sum::<f64>() / errs.len() as f64).sqrt()))
        })
        .collect()
}

/// Least-squares slope of `ln e` against `ln h`.
pub fn log_slope(pts: &[(f64, f64)]) -> f64 {
    let n = pts.len() as f64;
    let (sx, sy) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), &(h, e)| (a + h.ln(), b + e.ln()));
    let (mx, my) = (sx / n, sy / n);
    let (mut num, mut den) = (0.0, 0.0);
    for &(h, e) in pts {
        num += (h.ln() - mx) * (e.ln() - my);
        den += (h.ln() - mx).powi(2);
    }
    num / den
}

/// A parsed id.
#[derive(Clone, Debug, PartialEq)]
pub struct NnJ0Id {
    pub cfg: J0Config,
    pub off: bool,
}

impl NnJ0Id {
    pub fn parse(id: &str, sys: &System, rule: &WindowRule) -> Result<NnJ0Id> {
        let (stem, opts, proj) = id_parts(id);
        let variant = match stem {
            "nn-j0" => Variant::Plain,
            "nn-j0-ip" => Variant::Ip,
            _ => {
                return Err(Error::domain(
                    "arm",
                    id,
                    &format!("unknown learned J0 arm; known: {}", NnJ0::IDS),
                ))
            }
        };
        if proj {
            return Err(Error::domain(
                "arm",
                id,
                "the J0 arms have no projection (+proj): the doubled-space map is scored as it is",
            ));
        }
        let (mut seed, mut off) = (1, false);
        for o in opts {
            match o.split_once('=') {
                Some(("seed", s)) => seed = super::seed_option(s, o, id)?,
                None if o == "off" => off = true,
                _ => {
                    return Err(Error::domain(
                        "arm option",
                        format!("{o:?} in {id:?}"),
                        "options are seed=N and off",
                    ))
                }
            }
        }
        super::require_isco(id, sys, rule, "the learned J0 flow")?;
        Ok(NnJ0Id {
            cfg: J0Config::new(variant, seed),
            off,
        })
    }

    pub fn network_off(&self) -> String {
        format!("{}:off", self.cfg.variant.stem())
    }
}

impl NnJ0<f64> {
    pub fn from_id(id: &str, sys: &System, law: &ForceLaw<f64>, rule: &WindowRule) -> Result<NnJ0> {
        let nn = NnJ0Id::parse(id, sys, rule)?;
        let amp = nn.cfg.amp(law);
        let net = if nn.off {
            None
        } else {
            let name = nn.cfg.file_name();
            let (bytes, what) = super::named_bytes(&name)?;
            let w = SympWeights::from_bytes_keyed(&bytes, &what, &nn.cfg.key(sys, law))?;
            if w.extra.first() != Some(&amp) {
                return Err(Error::msg(format!(
                    "{what}: module amplitude does not match"
                )));
            }
            Some(Arc::new(w.net))
        };
        Ok(NnJ0 {
            id: id.to_string(),
            variant: nn.cfg.variant,
            net,
            amp,
            law: *law,
            kick: None,
        })
    }
}

impl ArmFamily for NnJ0<f64> {
    const PREFIX: &'static str = "nn-j0";
    const IDS: &'static str = "nn-j0[:seed=N|off], nn-j0-ip[:seed=N|off]";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        NnJ0::from_id(id, cx.sys, cx.law, cx.rule)
    }
}

impl FitArm for NnJ0<f64> {
    type Lifted<T: Real> = NnJ0<T>;
    fn law(&self) -> ForceLaw<f64> {
        self.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<NnJ0<T>> {
        // the trial force beyond the carried vacuum law, added by the Strang half kicks
        let kick = if drag.is_some() || eps.is_some() {
            let base: ForceLaw<T> = self.law.lift();
            let mut trial = base;
            trial.drag = drag.or(base.drag);
            if let Some(e) = eps {
                trial.eps = e;
            }
            Some((trial, base))
        } else {
            None
        };
        Ok(NnJ0 {
            id: self.id.clone(),
            variant: self.variant,
            net: self.net.clone(),
            amp: self.amp,
            law: self.law,
            kick,
        })
    }
}
