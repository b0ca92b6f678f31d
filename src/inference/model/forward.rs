//! Forward models for the instrument (SPEC 5): a vacuum map plus a trial secular rate.
//!
//! Four ways for the trial rate to enter, chosen by the fit spec:
//! - `Shift`: after every window, `w -> Pi[w; E(w) + dE, L(w) + dE/omega]`,
//!   `dE = Edot_theta(a) h` (the paper's freed secular scalar along the flux lock);
//! - `SplitShift`: the same shift split symmetrically about the vacuum window (half before
//!   it at the start's a, half after it at the end's a), which removes the leading cross
//!   term of the end-of-window shift (the phase the decaying orbit gains within a window);
//!   any rate, free functions included;
//! - `Generator`: the trial force inside the generator chi1 (force-law families only),
//!   which removes the cross term `exp(chi_vac + chi_drag) != Pi[exp(chi_vac); dE, dL]`;
//! - `Direct`: the trial force inside the full force law, integrated by DOP853: the exact
//!   model, and the floor of what any map-based fit can recover (with dual parameters, the
//!   solve runs over duals at the f64 solve's own accepted steps: exact derivatives).
//! Residuals are `wrap(angle_model(t_n) - phase_data(t_n))` continued along the model's own
//! window endpoints; endpoints past the data's end are masked. Generic over [`Real`]: with
//! dual parameters the residuals carry exact derivatives through the whole chain.

use crate::error::{Error, Result};
use crate::inference::model::rates::{Rate, RateModel};
use crate::maps::chain::{self, Chain, WindowRule};
use crate::maps::vacuum::{Lifted, VacuumArm};
use crate::physics::lanes::Lanes;
use crate::physics::projection::project_delta;
use crate::physics::real::{c, lift, val, vals, Real};
use crate::physics::system::{semi_major, Drag, ForceLaw, State, System};
use std::f64::consts::PI;

/// Most parameters forward-mode AD takes (one dual direction each).
pub const MAX_FORWARD_PARAMS: usize = 6;

/// How the trial rate enters the model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Entry {
    /// Secular shift after each window; `average_a`: the rate's a is the mean of the window's
    /// start and end (otherwise the start, as the paper).
    Shift { average_a: bool },
    /// Half the shift before each window (a at its start), half after it (a at its end).
    SplitShift,
    /// Trial force inside the generator.
    Generator,
    /// Trial force inside the DOP853 force law, at this tolerance.
    Direct { rtol: f64 },
}

impl Entry {
    pub fn name(&self) -> &'static str {
        match self {
            Entry::Shift { average_a: false } => "shift",
            Entry::Shift { average_a: true } => "shift(a averaged)",
            Entry::SplitShift => "split shift",
            Entry::Generator => "generator",
            Entry::Direct { .. } => "direct",
        }
    }
}

/// A forward model: the vacuum arm, its windows, the rate family and how it enters.
#[derive(Clone, Debug)]
pub struct Forward {
    pub sys: System,
    /// The vacuum arm (its law is the known vacuum force).
    pub arm: VacuumArm,
    pub rule: WindowRule,
    pub entry: Entry,
    /// The rate family (a free rate enters by the shift only).
    pub rate: Rate,
    /// End of the modelled span.
    pub t_end: f64,
    /// The power law with the opposite sign, `+kappa r^-p v` (kappa > 0 still, fitted as
    /// ln kappa): a tangential force that adds energy, e.g. an outward migration torque,
    /// which on circles is SPEC 7's torque with `K = -kappa`. A force-law model: it enters
    /// by the generator or the direct model, not by the shift.
    pub outward: bool,
}

/// Residuals of a model against data on the model's own (unmasked) endpoints.
#[derive(Clone, Debug)]
pub struct Residuals<T> {
    pub t: Vec<f64>,
    pub r: Vec<T>,
    /// Windows of the model chain (including masked ones).
    pub windows: usize,
}

impl<T: Real> Residuals<T> {
    /// RMS of the residuals (rad).
    pub fn rms(&self) -> f64 {
        if self.r.is_empty() {
            return f64::INFINITY;
        }
        (self.r.iter().map(|x| val(*x) * val(*x)).sum::<f64>() / self.r.len() as f64).sqrt()
    }
}

impl Forward {
    /// Whether the trial rate enters as a force (generator or direct), not as a shift.
    fn rate_is_a_force(&self) -> bool {
        matches!(self.entry, Entry::Generator | Entry::Direct { .. })
    }

    /// The same forward model on window map `arm` (an arm id) with windows `window` (a window
    /// label), the trial drag inside its generator: a rung of the auto arm's ladder
    /// (analysis::auto_arm).
    pub fn on_map(&self, arm: &str, window: &str) -> Result<Forward> {
        let rule = WindowRule::parse(window, &self.sys)?;
        let vac = VacuumArm::from_id(arm, &self.sys, self.sys.vacuum(), &rule)?;
        Ok(Forward {
            arm: vac,
            rule,
            entry: Entry::Generator,
            ..self.clone()
        })
    }

    /// The same forward model as the direct model (DOP853 through the force law) at `rtol`.
    pub fn on_direct(&self, rtol: f64) -> Forward {
        Forward {
            entry: Entry::Direct { rtol },
            ..self.clone()
        }
    }
}

impl Forward {
    /// Trial drag force for parameters `theta = (ln kappa, p)`: `-kappa r^-p v`, or with
    /// [`Forward::outward`] `+kappa r^-p v` (a drag of amplitude `-kappa`).
    fn drag<T: Real>(&self, theta: &[T]) -> Drag<T> {
        let k = theta[0].exp();
        Drag {
            kappa: if self.outward { -k } else { k },
            p: theta[1],
        }
    }

    /// Chain the model (theta = None: the vacuum model).
    pub fn chain<T: Real>(&self, theta: Option<&[T]>) -> Result<Chain<T>> {
        self.chain_with(theta, None, self.t_end)
    }

    /// [`Forward::chain`] with the radiation-reaction coupling replaced (`eps`: a fitted
    /// vacuum parameter; it sets the law and the start `z0 = (1, 0, -64 eps / 5, 1)`) and
    /// the span ending at `t_end`.
    pub fn chain_with<T: Real>(
        &self,
        theta: Option<&[T]>,
        eps: Option<T>,
        t_end: f64,
    ) -> Result<Chain<T>> {
        let mut z0: [T; 4] = lift(&self.sys.z0());
        if let Some(e) = eps {
            z0[2] = e * (-64.0 / 5.0);
        }
        if self.outward && theta.is_some() && !self.rate_is_a_force() {
            return Err(Error::msg(format!(
                "the outward power law is a force: it enters by the generator or the direct model, not by the {} (model.entry)",
                self.entry.name()
            )));
        }
        match self.entry {
            Entry::Shift { average_a } => {
                let arm = self.arm.lift_with::<T>(None, eps)?;
                let rate = self.rate;
                chain::run(
                    &arm,
                    &self.rule,
                    &self.sys,
                    &z0,
                    t_end,
                    |z, w, h| match theta {
                        None => Ok(*w),
                        Some(th) => shift(&rate, th, z, w, h, average_a, T::zero()).map(|s| s.0),
                    },
                )
            }
            Entry::SplitShift => {
                let arm = self.arm.lift_with::<T>(None, eps)?;
                self.split_chain(&arm, theta, &z0, t_end)
            }
            Entry::Generator if self.rate.is_free() => Err(Error::msg(
                "a free rate enters by the shift only (entry = \"shift\")",
            )),
            Entry::Generator => {
                let arm = self.arm.lift_with::<T>(theta.map(|t| self.drag(t)), eps)?;
                chain::run(&arm, &self.rule, &self.sys, &z0, t_end, |_, w, _| Ok(*w))
            }
            Entry::Direct { .. } => Err(Error::msg(
                "the direct model is evaluated by Forward::direct_angles",
            )),
        }
    }

    /// The split-shift chain: `z -> Pi_half(M(Pi_half(z)))`, each half-shift's a at its own
    /// state (the chain rules of [`chain::run`]).
    fn split_chain<T: Real>(
        &self,
        arm: &Lifted<T>,
        theta: Option<&[T]>,
        z0: &[T; 4],
        t_end: f64,
    ) -> Result<Chain<T>> {
        let rate = self.rate;
        let half = |z: &[T; 4], h: T| match theta {
            None => Ok(*z),
            Some(th) => shift(&rate, th, z, z, h * 0.5, false, T::zero()).map(|s| s.0),
        };
        chain::run_hooked(arm, &self.rule, &self.sys, z0, t_end, half, |_, w, h| {
            half(w, h)
        })
    }

    /// The direct model's grid: one initial orbital period apart, to `t_end`.
    fn direct_grid(&self) -> Result<Vec<f64>> {
        let step = crate::physics::system::t_orb(&self.sys.z0())?;
        let n = (self.t_end / step).floor() as usize;
        Ok((0..=n).map(|i| (i as f64 * step).min(self.t_end)).collect())
    }

    /// The direct model's angles on a grid of one initial orbital period, in any scalar: the
    /// truth's DOP853 solve (same tolerances, same checks on the real parts; over f64 the
    /// truth's own bits), over dual numbers for derivatives. Its step control reads
    /// real parts only, and the real parts are the f64 solve's bits (the drag is `kappa
    /// exp(-p ln r)` in both), so it takes the f64 solve's accepted steps and the lanes are
    /// the exact derivative of that discrete model, its dense output included.
    pub fn direct_angles<T: Real>(
        &self,
        theta: Option<&[T]>,
        rtol: f64,
    ) -> Result<(Vec<f64>, Vec<T>)> {
        use crate::integrators::dop853::{self, Options};
        use crate::physics::system::{check_state, PhaseTrack};
        let mut law: ForceLaw<T> = self.arm.law().lift();
        if let Some(th) = theta {
            law.drag = Some(self.drag(th));
        }
        let z0 = self.sys.z0();
        check_state(&self.sys, &z0, 0.0)?;
        let opt = Options::new(rtol, 1e-3 * rtol).dense(true);
        let mut track = PhaseTrack::new(&z0, 0.0);
        let sol = dop853::solve(
            |_t, z: &[T; 4]| law.rhs(z),
            0.0,
            &lift(&z0),
            self.t_end,
            &opt,
            |t, z| track.check(&self.sys, &vals(z), t),
        )?;
        let dense = sol
            .dense
            .ok_or_else(|| Error::msg("DOP853 kept no dense output"))?;
        let t = self.direct_grid()?;
        let ang = t
            .iter()
            .map(|&ti| dense.eval(ti).map(|z| z[1].atan2(z[0])))
            .collect::<Result<_>>()?;
        Ok((t, ang))
    }

    /// The direct model's unwrapped orbital phase at model times `s t_i` (`t` ascending,
    /// `s t_last` the span's end), with the drag `theta` (None: vacuum) and the coupling
    /// `eps` in any scalar: the likelihood's exact forward model (issue 30). The DOP853 solve
    /// of [`Forward::direct_angles`] (step control on the real parts, so the lanes are the
    /// exact derivative of the discrete model) from `z0` at this eps; the angle at each time
    /// from its dense output, put on the branch of the f64 truth's unwrapped phase (the
    /// same solve: the branch is a constant 2 pi k, without derivative); and the clock's
    /// derivative by the chain rule, `d phase(s t) / ds = t omega`, with `omega = L / r^2`
    /// from the state (the dense output is read at the real time `val(s) t`).
    pub fn direct_phase<T: Real>(
        &self,
        theta: Option<&[T]>,
        eps: T,
        s: T,
        t: &[f64],
        rtol: f64,
    ) -> Result<Vec<T>> {
        let Some(&t_last) = t.last() else {
            return Ok(Vec::new());
        };
        let sv = val(s);
        let ds = s - c::<T>(sv);
        self.direct_phase_with(theta, eps, sv * t_last, rtol, t.len(), |i| {
            (sv * t[i], ds * t[i])
        })
    }

    /// [`Forward::direct_phase`] at model times `tm` given in any scalar (ascending; e.g.
    /// `s tau(t_i)` under a line-of-sight acceleration): the dense output at the real time
    /// `val(tm)`, the lanes by the chain rule `d phase / d tm = omega`.
    pub fn direct_phase_at<T: Real>(
        &self,
        theta: Option<&[T]>,
        eps: T,
        tm: &[T],
        rtol: f64,
    ) -> Result<Vec<T>> {
        let Some(&t_last) = tm.last() else {
            return Ok(Vec::new());
        };
        self.direct_phase_with(theta, eps, val(t_last), rtol, tm.len(), |i| {
            let v = val(tm[i]);
            (v, tm[i] - c::<T>(v))
        })
    }

    /// The direct solve to `t_end`, read at `n` model times: `time(i)` is the i-th's real
    /// time and its derivative part (a dual with zero real part).
    fn direct_phase_with<T: Real>(
        &self,
        theta: Option<&[T]>,
        eps: T,
        t_end: f64,
        rtol: f64,
        n: usize,
        time: impl Fn(usize) -> (f64, T),
    ) -> Result<Vec<T>> {
        use crate::integrators::dop853::{self, Options};
        use crate::integrators::truth::Truth;
        use crate::physics::system::{check_state, PhaseTrack};
        let mut law: ForceLaw<T> = self.arm.law().lift();
        law.eps = eps;
        if let Some(th) = theta {
            law.drag = Some(self.drag(th));
        }
        let mut z0: [T; 4] = lift(&self.sys.z0());
        z0[2] = eps * (-64.0 / 5.0);
        let z0v = vals(&z0);
        check_state(&self.sys, &z0v, 0.0)?;
        let opt = Options::new(rtol, 1e-3 * rtol).dense(true);
        let mut track = PhaseTrack::new(&z0v, 0.0);
        let sol = dop853::solve(
            |_t, z: &[T; 4]| law.rhs(z),
            0.0,
            &z0,
            t_end,
            &opt,
            |tt, z| track.check(&self.sys, &vals(z), tt),
        )?;
        let dense = sol
            .dense
            .ok_or_else(|| Error::msg("DOP853 kept no dense output"))?;
        // the branch: the f64 truth of the same law and start (its unwrapped phase)
        let law_f = ForceLaw {
            eps: val(eps),
            drag: law.drag.map(|d| Drag {
                kappa: val(d.kappa),
                p: val(d.p),
            }),
            radial: law.radial.map(val),
            env: law.env.map(|e| e.map(val)),
        };
        let truth = Truth::solve_from(&self.sys, &law_f, &z0v, t_end, rtol)?;
        (0..n)
            .map(|i| {
                let (tv, dt) = time(i);
                let tm = tv.min(t_end);
                let z = dense.eval(tm)?;
                let a = z[1].atan2(z[0]);
                let branch = truth.phase_at(tm)? - val(a);
                let omega = (z[0] * z[3] - z[1] * z[2]) / (z[0] * z[0] + z[1] * z[1]);
                Ok(a + branch + dt * omega)
            })
            .collect()
    }

    /// Residuals of the model against `data` (a phase at any t, `None` past its range).
    pub fn residuals<T: Real>(
        &self,
        theta: Option<&[T]>,
        data: &DataFn<'_>,
    ) -> Result<Residuals<T>> {
        let (t, ang): (Vec<T>, Vec<T>) = match self.entry {
            Entry::Direct { rtol } => {
                let (t, a) = self.direct_angles(theta, rtol)?;
                (t.into_iter().map(c).collect(), a)
            }
            _ => {
                let ch = self.chain(theta)?;
                let a = ch.z.iter().map(|z| z[1].atan2(z[0])).collect();
                (ch.t, a)
            }
        };
        continued_residuals(&t, &ang, data)
    }
}

/// The secular shift `w -> Pi[w; E(w) + dE, L(w) + dE/omega]`, `dE = Edot(a) h + u` (`u`: an
/// extra input, zero in the model, seeded for the adjoint). Returns the shifted state and `a`.
#[allow(clippy::too_many_arguments)]
pub fn shift<T: Real, R: RateModel>(
    rate: &R,
    th: &[T],
    z: &[T; 4],
    w: &[T; 4],
    h: T,
    average_a: bool,
    u: T,
) -> Result<([T; 4], T)> {
    let a = if average_a {
        (semi_major(z) + semi_major(w)) * 0.5
    } else {
        semi_major(z)
    };
    let de = rate.edot(th, a) * h + u;
    let omega = (a * a * a).sqrt().recip();
    Ok((project_delta(w, de, de / omega, w)?, a))
}

/// Mean square residual and its gradient by the adjoint method.
#[derive(Clone, Debug)]
pub struct AdjointGrad {
    pub ms: f64,
    pub grad: Vec<f64>,
    /// Unmasked residuals.
    pub n: usize,
}

/// One window's linearisation: `z' = F(z, u1, u2)`, `t' = t + h(z)`, with the energy
/// inputs `dE_k = Edot(a_k) h_k + u_k` (the shift: one; the split shift: two halves).
struct WindowLin {
    /// `dz'/dz` (row i: component i of z'), `dz'/du1`, `dz'/du2` in columns 4, 5.
    jz: [[f64; 6]; 4],
    /// `dh/dz`.
    jh: [f64; 4],
    /// Each input's `(h_k, a_k)` (values; `h_k = 0` where unused).
    parts: [(f64, f64); 2],
}

/// The chain linearised about theta: its endpoints, residuals and each window's Jacobian.
struct Linearisation {
    ts: Vec<f64>,
    zs: Vec<State>,
    res: Residuals<f64>,
    lin: Vec<WindowLin>,
}

impl Forward {
    /// One forward sweep that stores each window's Jacobian (forward-mode AD in the 4 state
    /// components and the shifts' energy inputs: `Lanes<6>`, independent of the number of
    /// rate parameters). Shift entries only.
    fn linearise(&self, theta: &[f64], data: &DataFn<'_>) -> Result<Linearisation> {
        type D6 = Lanes<6>;
        let (split, average_a) = match self.entry {
            Entry::Shift { average_a } => (false, average_a),
            Entry::SplitShift => (true, false),
            _ => return Err(Error::msg("the adjoint gradient needs a shift entry")),
        };
        if theta.len() != self.rate.n_params() {
            return Err(Error::msg(format!(
                "{} rate parameters given, the {} rate has {}",
                theta.len(),
                self.rate.kind(),
                self.rate.n_params()
            )));
        }
        let arm = self.arm.lift::<D6>(None)?;
        let th6: Vec<D6> = theta.iter().map(|&x| D6::from(x)).collect();
        let d = |x: &D6| x.eps;
        // each window starts from a freshly seeded state (derivatives in its 4 components)
        let seed =
            |z: &State| -> [D6; 4] { std::array::from_fn(|i| D6::constant(z[i]).derivative(i)) };
        let u1 = || D6::constant(0.0).derivative(4);
        let u2 = || D6::constant(0.0).derivative(5);
        let mut lin: Vec<WindowLin> = Vec::new();
        // store the window's Jacobian and return its endpoint, reseeded
        let mut record = |w: &[D6; 4], hd: D6, parts: [(f64, f64); 2]| {
            let mut jz = [[0.0; 6]; 4];
            for i in 0..4 {
                jz[i] = d(&w[i]);
            }
            let dh = d(&hd);
            lin.push(WindowLin {
                jz,
                jh: [dh[0], dh[1], dh[2], dh[3]],
                parts,
            });
            seed(&vals(w))
        };
        let z0 = seed(&self.sys.z0());
        let ch = if split {
            let first = std::cell::Cell::new((0.0, 0.0));
            chain::run_hooked(
                &arm,
                &self.rule,
                &self.sys,
                &z0,
                self.t_end,
                |z, hd| {
                    let half = hd * 0.5;
                    let (z1, a1) = shift(&self.rate, &th6, z, z, half, false, u1())?;
                    first.set((val(half), val(a1)));
                    Ok(z1)
                },
                |_, w, hd| {
                    let half = hd * 0.5;
                    let (w, a2) = shift(&self.rate, &th6, w, w, half, false, u2())?;
                    Ok(record(&w, hd, [first.get(), (val(half), val(a2))]))
                },
            )?
        } else {
            chain::run(&arm, &self.rule, &self.sys, &z0, self.t_end, |z, w, hd| {
                let (w, a) = shift(&self.rate, &th6, z, w, hd, average_a, u1())?;
                Ok(record(&w, hd, [(val(hd), val(a)), (0.0, 1.0)]))
            })?
        };
        let (ts, zs) = ch.values();
        let ang: Vec<f64> = zs.iter().map(|z| z[1].atan2(z[0])).collect();
        let res = continued_residuals(&ts, &ang, data)?;
        Ok(Linearisation { ts, zs, res, lin })
    }

    /// Mean square residual against `data` and its exact gradient in theta by the sweep of
    /// `Forward::linearise` and one reverse sweep `lambda_n = dJ/dz_n`. The parameters
    /// enter only through `dE = Edot(a; theta) h` of each shift, so `dJ/dtheta = sum_n
    /// sum_k (lambda_{n+1} . dz_{n+1}/du_k) h_k dEdot/dtheta(a_k)`. Shift entries only.
    pub fn adjoint_ms_grad(&self, theta: &[f64], data: &DataFn<'_>) -> Result<AdjointGrad> {
        let Linearisation { ts, zs, res, lin } = self.linearise(theta, data)?;
        let n = res.r.len();
        let nf = n as f64;
        let ms = res.r.iter().map(|r| r * r).sum::<f64>() / nf;
        // reverse sweep over endpoints n .. 1 (endpoint i is chain index i)
        let p = theta.len();
        let mut grad = vec![0.0; p];
        let mut dedot = vec![0.0; p];
        let mut lz = [0.0; 4];
        let mut lt = 0.0;
        for i in (1..=n).rev() {
            let zi = &zs[i];
            let r = res.r[i - 1];
            let (_, dd) = data(ts[i]).unwrap_or((0.0, 0.0));
            let g = 2.0 * r / nf;
            // d atan2(y, x) = (x dy - y dx) / r^2
            let r2 = zi[0] * zi[0] + zi[1] * zi[1];
            lz[0] += -g * zi[1] / r2;
            lz[1] += g * zi[0] / r2;
            lt += -g * dd;
            // window i-1 -> i
            let wl = &lin[i - 1];
            for (col, &(hk, ak)) in wl.parts.iter().enumerate() {
                if hk == 0.0 {
                    continue;
                }
                let lu: f64 = (0..4).map(|k| lz[k] * wl.jz[k][4 + col]).sum();
                self.rate.edot_grad(theta, ak, &mut dedot);
                for k in 0..p {
                    grad[k] += lu * hk * dedot[k];
                }
            }
            let mut prev = [0.0; 4];
            for (j, pj) in prev.iter_mut().enumerate() {
                *pj = (0..4).map(|k| lz[k] * wl.jz[k][j]).sum::<f64>() + lt * wl.jh[j];
            }
            lz = prev;
        }
        Ok(AdjointGrad { ms, grad, n })
    }

    /// The residual vector and its exact Jacobian in theta from the same linearisation, by
    /// carrying the state's sensitivity `S_n = dz_n/dtheta` (4 x P) and the time's `T_n`
    /// forward through the stored window Jacobians: `S_{n+1} = Jz S_n + sum_k Ju_k h_k
    /// dEdot/dtheta(a_k)`, `T_{n+1} = T_n + dh/dz . S_n`. Its cost is the one 6-lane sweep
    /// plus ~24 P flops a window, whatever P (the MLP's 26 weights: one sweep, against four
    /// passes of 7 lanes through the whole chain). Shift entries only.
    pub fn linearised_jacobian(
        &self,
        theta: &[f64],
        data: &DataFn<'_>,
    ) -> Result<(Vec<f64>, Vec<Vec<f64>>)> {
        let Linearisation { ts, zs, res, lin } = self.linearise(theta, data)?;
        let p = theta.len();
        let n = res.r.len();
        let mut s = vec![[0.0; 4]; p]; // s[q][i] = dz_i / dtheta_q
        let mut tq = vec![0.0; p];
        let mut dedot = vec![0.0; p];
        let mut gk = [vec![0.0; p], vec![0.0; p]];
        let mut jac = Vec::with_capacity(n);
        for i in 1..=n {
            let wl = &lin[i - 1];
            for (col, &(hk, ak)) in wl.parts.iter().enumerate() {
                if hk == 0.0 {
                    gk[col].iter_mut().for_each(|g| *g = 0.0);
                    continue;
                }
                self.rate.edot_grad(theta, ak, &mut dedot);
                for q in 0..p {
                    gk[col][q] = hk * dedot[q];
                }
            }
            for q in 0..p {
                let sq = s[q];
                tq[q] += (0..4).map(|j| wl.jh[j] * sq[j]).sum::<f64>();
                let mut next = [0.0; 4];
                for (k, nk) in next.iter_mut().enumerate() {
                    let row = &wl.jz[k];
                    *nk = row[0] * sq[0]
                        + row[1] * sq[1]
                        + row[2] * sq[2]
                        + row[3] * sq[3]
                        + row[4] * gk[0][q]
                        + row[5] * gk[1][q];
                }
                s[q] = next;
            }
            let zi = &zs[i];
            let (_, dd) = data(ts[i]).unwrap_or((0.0, 0.0));
            let r2 = zi[0] * zi[0] + zi[1] * zi[1];
            jac.push(
                (0..p)
                    .map(|q| (zi[0] * s[q][1] - zi[1] * s[q][0]) / r2 - dd * tq[q])
                    .collect(),
            );
        }
        Ok((res.r, jac))
    }
}

/// A data phase history as a function of time: `(phase, dphase/dt)` at t, `None` outside
/// its range. The derivative carries the moving grid into the residuals' derivatives.
pub type DataFn<'a> = dyn Fn(f64) -> Option<(f64, f64)> + Sync + 'a;

/// `wrap(angle_n - data(t_n))` continued along n, from n = 1, masked past the data. With dual
/// numbers the data phase is expanded to first order about the endpoint's real time, so the
/// derivative includes the motion of the model's grid.
pub fn continued_residuals<T: Real>(t: &[T], ang: &[T], data: &DataFn<'_>) -> Result<Residuals<T>> {
    let mut out = Residuals {
        t: Vec::with_capacity(t.len()),
        r: Vec::with_capacity(t.len()),
        windows: t.len().saturating_sub(1),
    };
    let mut prev = 0.0_f64;
    for i in 1..t.len() {
        let tv = val(t[i]);
        let Some((d, dd)) = data(tv) else { break };
        let raw = val(ang[i]) - d;
        // the integer number of turns that keeps the difference continuous
        let k = ((raw - prev) / (2.0 * PI)).round();
        let r = if T::NDERIV > 0 {
            ang[i] - (t[i] - tv) * dd
        } else {
            ang[i]
        } - (d + 2.0 * PI * k);
        prev = val(r);
        out.t.push(tv);
        out.r.push(r);
    }
    if out.r.is_empty() {
        return Err(Error::msg(
            "no model endpoint falls inside the data's time range",
        ));
    }
    Ok(out)
}

/// The vacuum law plus a drag, for building data or direct models.
pub fn law_with(sys: &System, kappa: f64, p: f64, beta: f64) -> ForceLaw<f64> {
    let mut law = sys.vacuum();
    if kappa > 0.0 {
        law = law.with_drag(kappa, p);
    }
    if beta > 0.0 {
        law = law.with_radial(beta);
    }
    law
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::real::DualSVec64;

    fn model(entry: Entry, arm: &str) -> Forward {
        let sys = System::paper();
        Forward {
            sys,
            arm: VacuumArm::J2(crate::maps::j2::J2::from_id(arm, sys.vacuum()).unwrap()),
            rule: WindowRule::Orbits(1.0),
            entry,
            rate: Rate::PowerLaw,
            t_end: 60.0,
            outward: false,
        }
    }

    /// Exact AD derivatives of every residual through the chained map, against central
    /// differences (tolerance: FD truncation ~ h^2 |r'''| and rounding ~ 1e-16/h).
    #[test]
    fn ad_residual_derivatives_match_finite_differences() {
        for (entry, arm) in [
            (Entry::Shift { average_a: false }, "j2-exp1"),
            (Entry::Generator, "j2-exp1"),
            (Entry::Shift { average_a: true }, "j2-single+proj"),
            (Entry::SplitShift, "j2-exp1"),
        ] {
            let fwd = model(entry, arm);
            let th = [(3e-6f64).ln(), 1.0];
            let data = |t: f64| Some((t * 1.0 + 0.01 * t * t, 1.0 + 0.02 * t)); // any smooth phase history
            let td = [
                DualSVec64::<2>::from(th[0]).derivative(0),
                DualSVec64::<2>::from(th[1]).derivative(1),
            ];
            let ad = fwd.residuals(Some(&td[..]), &data).unwrap();
            for k in 0..2 {
                let hstep = 1e-4;
                let mut tp = th;
                tp[k] += hstep;
                let mut tm = th;
                tm[k] -= hstep;
                let rp = fwd.residuals::<f64>(Some(&tp), &data).unwrap();
                let rm = fwd.residuals::<f64>(Some(&tm), &data).unwrap();
                assert_eq!(rp.r.len(), ad.r.len());
                for i in 0..ad.r.len() {
                    let fd = (rp.r[i] - rm.r[i]) / (2.0 * hstep);
                    let d = ad.r[i]
                        .eps
                        .unwrap_generic(nalgebra::Const::<2>, nalgebra::Const::<1>)[k];
                    assert!(
                        (fd - d).abs() < 1e-6 * (1.0 + d.abs()) + 1e-9,
                        "{arm} {entry:?} k={k} i={i}: fd {fd:e} ad {d:e}"
                    );
                }
            }
        }
    }

    /// The lean dual (`Lanes`, physics/lanes.rs) and num-dual's `DualSVec64` give the same
    /// residuals and the same derivatives through the whole chained map, to round-off: the
    /// rules are the same, only the order of a few products differs (1e-12 relative on
    /// derivatives that are sums over ~10 windows of ~1e2 terms each).
    #[test]
    fn lanes_agree_with_num_dual_through_the_chain() {
        for (entry, arm) in [
            (Entry::Shift { average_a: false }, "j2-exp"),
            (Entry::Generator, "j2-exp1"),
            (Entry::Shift { average_a: true }, "j2-omega2+proj"),
            (Entry::SplitShift, "j2-exp1"),
        ] {
            let fwd = model(entry, arm);
            let th = [(3e-6f64).ln(), 1.0];
            let data = |t: f64| Some((t * 1.0 + 0.01 * t * t, 1.0 + 0.02 * t));
            let nd = [
                DualSVec64::<2>::from(th[0]).derivative(0),
                DualSVec64::<2>::from(th[1]).derivative(1),
            ];
            let ld = [
                Lanes::<2>::constant(th[0]).derivative(0),
                Lanes::<2>::constant(th[1]).derivative(1),
            ];
            let a = fwd.residuals(Some(&nd[..]), &data).unwrap();
            let b = fwd.residuals(Some(&ld[..]), &data).unwrap();
            assert_eq!(a.r.len(), b.r.len());
            for (x, y) in a.r.iter().zip(&b.r) {
                assert!(
                    (val(*x) - y.re).abs() <= 1e-13 * (1.0 + y.re.abs()),
                    "{arm}: value"
                );
                let dx = x
                    .eps
                    .unwrap_generic(nalgebra::Const::<2>, nalgebra::Const::<1>);
                for k in 0..2 {
                    assert!(
                        (dx[k] - y.eps[k]).abs() <= 1e-12 * (1.0 + dx[k].abs()),
                        "{arm} {entry:?} lane {k}: {:e} vs {:e}",
                        dx[k],
                        y.eps[k]
                    );
                }
            }
        }
    }

    /// The Jacobian carried through the stored window linearisations equals the one from
    /// dual lanes over the parameters: the same derivative, two summation orders (1e-10
    /// relative: sums over ~10 windows of products of O(1e2) entries), and its residuals
    /// are the f64 model's to round-off (the lifted arm rounds a few operations apart: 1e-12
    /// absolute on phases of ~1e2 rad).
    #[test]
    fn linearised_jacobian_matches_forward_mode() {
        for (entry, arm) in [
            (Entry::Shift { average_a: false }, "j2-exp"),
            (Entry::Shift { average_a: true }, "j2-omega2+proj"),
            (Entry::SplitShift, "j2-exp1"),
        ] {
            let fwd = model(entry, arm);
            let th = [(3e-6f64).ln(), 1.3];
            let data = |t: f64| Some((t * 1.0 + 0.01 * t * t, 1.0 + 0.02 * t));
            let ld = [
                Lanes::<2>::constant(th[0]).derivative(0),
                Lanes::<2>::constant(th[1]).derivative(1),
            ];
            let want = fwd.residuals(Some(&ld[..]), &data).unwrap();
            let plain = fwd.residuals::<f64>(Some(&th), &data).unwrap();
            let (r, jac) = fwd.linearised_jacobian(&th, &data).unwrap();
            assert_eq!(r.len(), want.r.len());
            for i in 0..r.len() {
                assert!(
                    (r[i] - plain.r[i]).abs() <= 1e-12,
                    "{arm}: residual {i}: {} vs {}",
                    r[i],
                    plain.r[i]
                );
                for k in 0..2 {
                    let w = want.r[i].eps[k];
                    assert!(
                        (jac[i][k] - w).abs() <= 1e-10 * (1.0 + w.abs()),
                        "{arm} {entry:?} i={i} k={k}: {:e} vs {w:e}",
                        jac[i][k]
                    );
                }
            }
        }
    }
    /// The direct DOP853 model over dual numbers: its real parts are the f64 model's bits
    /// (the same accepted steps), the f64 model is the truth's solve bit for bit, and its lanes the derivative of the residuals in (ln
    /// kappa, p), against central differences of the f64 model (h = 1e-4; truncation
    /// ~h^2 |r'''| < 1e-9). The difference quotient is taken between two solves with their
    /// own step sequences, which the AD holds fixed; that jitters it by (solution change
    /// between step sequences, ~1e-12) / 2h: tolerance 5e-8 rad absolute (measured worst
    /// 1.2e-8), against derivatives of 1.5e-3 (p) and 0.40 (ln kappa): a wrong derivative
    /// would be off by its own size.
    #[test]
    fn direct_model_derivatives_are_exact() {
        let mut fwd = model(Entry::Direct { rtol: 1e-12 }, "j2-exp");
        fwd.t_end = 300.0;
        let th = [(3e-6f64).ln(), 1.0];
        let data = |t: f64| Some((t * 0.9, 0.9));
        let ld = [
            Lanes::<2>::constant(th[0]).derivative(0),
            Lanes::<2>::constant(th[1]).derivative(1),
        ];
        let ad = fwd.residuals(Some(&ld[..]), &data).unwrap();
        let plain = fwd.residuals::<f64>(Some(&th), &data).unwrap();
        assert_eq!(ad.r.len(), plain.r.len());
        assert!(ad.r.len() > 40);
        for (a, p) in ad.r.iter().zip(&plain.r) {
            assert_eq!(a.re, *p, "the dual solve's real parts are the f64 solve's");
        }
        // and the f64 solve is the truth's own (the data's integrator), bit for bit
        let mut law = fwd.arm.law();
        law.drag = Some(fwd.drag(&th));
        let truth =
            crate::integrators::truth::Truth::solve(&fwd.sys, &law, fwd.t_end, 1e-12).unwrap();
        let (ts, ang) = fwd.direct_angles::<f64>(Some(&th), 1e-12).unwrap();
        for (t, a) in ts.iter().zip(&ang) {
            assert_eq!(*a, truth.angle_at(*t).unwrap(), "t = {t}");
        }
        let vac = fwd.residuals::<f64>(None, &data).unwrap();
        let signal = (plain.r.last().unwrap() - vac.r.last().unwrap()).abs();
        assert!(signal > 1e-3, "the drag must move the phase: {signal:e}");
        for k in 0..2 {
            let h = 1e-4;
            let (mut tp, mut tm) = (th, th);
            tp[k] += h;
            tm[k] -= h;
            let rp = fwd.residuals::<f64>(Some(&tp), &data).unwrap();
            let rm = fwd.residuals::<f64>(Some(&tm), &data).unwrap();
            let scale = ad.r.iter().fold(0.0f64, |m, r| m.max(r.eps[k].abs()));
            for i in 0..ad.r.len() {
                let fd = (rp.r[i] - rm.r[i]) / (2.0 * h);
                assert!(
                    (fd - ad.r[i].eps[k]).abs() <= 5e-8 + 1e-9 * scale,
                    "k={k} i={i}: fd {fd:e} ad {:e}",
                    ad.r[i].eps[k]
                );
            }
        }
    }
}
