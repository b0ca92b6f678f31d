//! SIMFONIA-J2: the network-free Magnusian maps (paper Sec. 2.3, SPEC 4).
//!
//! In the interaction picture of the Kepler flow, a window of length h is
//! `PhiK_h(exp(V)(z))` with the Magnus generator `V = Omega1 (+ Omega2)`:
//! `Omega1(w) = chi1(w, h) = int_0^h A(s)(w) ds`, `A(s)(w) = M(s; w)^-1 F(PhiK_s(w))`,
//! `Omega2 = 1/2 int_0^h ds1 int_0^s1 ds2 [A(s2), A(s1)]` with
//! `[X, Y](w) = DY(w) X(w) - DX(w) Y(w)`. Quadrature: Gauss–Legendre on the window (nodes
//! scaled with the window's share of an orbit), the inner integral by the rule's spectral
//! integration matrix. Pull-backs and the Jacobians of A come from forward-mode AD through
//! the Kepler flow (nested duals), so everything here is generic over [`Real`].
//!
//! The exponential (time-1 flow of the field V): `Single` (z + V(z), the single bracket),
//! `Midpoint1` (the paper's single implicit-midpoint step, iterated to its fixed point), and
//! the converged flow (`Midpoint(K)`, `Rk4(K)`, or `Converged(tol)`: RK4 sub-steps doubled
//! until two successive results agree to tol). Optional shell projection with flux targets
//! integrated along a chosen window arc (default: the map's own arc
//! `s -> PhiK_s(z + chi1(z, s))`).

use crate::error::{Error, Result};
use crate::maps::registry::{ArmContext, ArmFamily, FitArm};
use crate::maps::WindowMap;
use crate::physics::kepler::{
    flow_chi_from, flow_warm, pullback, pullback_warm, pullback_with, Elements, Warm,
};
use crate::physics::projection::project_delta;
use crate::physics::quadrature::{gauss, GaussRule};
use crate::physics::real::{c, val, vals, Dual, Real};
use crate::physics::system::{eccentricity, energy, period_of_energy, Drag, ForceLaw};
use serde::{Deserialize, Serialize};
use std::cell::RefCell;

/// The Magnus generator.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Generator {
    /// No generator (V = 0): pure Kepler drift (the control arm).
    Zero,
    /// `V = Omega1 = chi1`.
    Omega1,
    /// `V = Omega1 + Omega2`.
    Omega12,
}

/// How `exp(V)` is taken.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Exponential {
    /// `z + V(z)` (first-order; with Omega1 the paper's "z + chi1").
    Single,
    /// One implicit-midpoint step of size 1, `u = w + V((w+u)/2)`, iterated to its fixed
    /// point (the paper's "converged implicit midpoint"; 2nd order in V).
    Midpoint1,
    /// K implicit-midpoint sub-steps of size 1/K (symmetric, 2nd order in 1/K).
    Midpoint(usize),
    /// K classical RK4 sub-steps of size 1/K (4th order in 1/K).
    Rk4(usize),
    /// RK4 sub-steps doubled (1, 2, 4, ...) until successive results agree to `tol` (max norm
    /// on the state; the finer result is returned).
    Converged(f64),
    /// `ceil(k h / T_orb)` RK4 sub-steps (at least 1): the default converged exponential
    /// (one sub-step per orbit agrees with 4 per orbit to 4 digits of the chained phase).
    Rk4PerOrbit(f64),
}

/// Along which window arc the projection's flux targets are integrated.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Arc {
    /// The map's own arc `s -> PhiK_s(z + chi1(z, s))` (partial-window generators).
    Own,
    /// The interaction-picture midpoint arc `s -> PhiK_s((z + u)/2)` (second order).
    Midpoint,
    /// The Kepler arc from z alone `s -> PhiK_s(z)` (first order).
    Start,
    /// The own arc improved by one Picard iteration in the interaction picture: `s ->
    /// PhiK_s(z + int_0^s A(z + chi1(z, sigma), sigma) dsigma)`, the field pulled back at the
    /// own arc's nodes and integrated by the rule's collocation matrix (`arc=picard`). The
    /// own arc misses the perturbation's second order: over one orbit its targets are off by
    /// 2e-6 relative, growing as h^5 (examples/projection_study.rs), which is what fails
    /// the per-orbit projection. `Picard(k)`: `k` iterations (`arc=picard`, `arc=picard2`,
    /// `arc=picard3`).
    Picard(u8),
}

/// Number of Gauss nodes for a window: `max(min, ceil(per_orbit * h / T_orb))`, or fixed;
/// with `long`, windows that reach [`LONG_FROM`] nodes take only `max(LONG_FROM, ceil(long *
/// h / T_orb))`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NodeRule {
    pub min: usize,
    pub per_orbit: f64,
    pub fixed: Option<usize>,
    pub long: Option<f64>,
}

impl Default for NodeRule {
    fn default() -> Self {
        NodeRule {
            min: 4,
            per_orbit: 16.0,
            fixed: None,
            long: None,
        }
    }
}

/// The default rule of every J2 arm. Its `long` part applies only where a map needs the
/// full-window integral chi1 alone (Omega1, no projection; decided per window by
/// `J2::rule`): Gauss–Legendre is exact to degree 2n - 1 there, so a window of half an orbit or more needs
/// only 8 nodes per orbit, and at least [`LONG_FROM`] nodes (spectral convergence is in the
/// node count: 4 and 5 nodes on half an orbit give endpoints 1e-9 apart, 8 and 16 on one orbit
/// chi1 values 2.4e-13 apart on |chi1| = 9.5e-4). The partial integrals behind Omega2 and the projection's own-arc targets (the
/// integration matrix, exact to degree n - 1) keep 16 per orbit. Chained end phase of
/// j2-exp@orbit over 0.9 t_coal against 16 per orbit: 7 per orbit 4.4e-9 rad, 8 2.8e-10, 32 at
/// rounding (6e-14); the truth's own error is 4.2e-8 (tests/j2.rs,
/// `chained_phase_converges_with_nodes_per_orbit`).
pub const CHI1_NODES: NodeRule = NodeRule {
    min: 4,
    per_orbit: 16.0,
    fixed: None,
    long: Some(8.0),
};

/// The node count from which [`NodeRule::long`] applies.
pub const LONG_FROM: usize = 8;

/// Largest eccentricity of a window's start at which [`NodeRule::long`] applies: the
/// pulled-back field's harmonics fall as e^k, and the convergence above is for the paper's
/// quasi-circular inspiral (e ~ 3e-5); a more eccentric window takes the 16-per-orbit rule.
pub const LONG_E_MAX: f64 = 0.01;

impl NodeRule {
    pub fn count(&self, h: f64, t_orb: f64) -> usize {
        if let Some(n) = self.fixed {
            return n;
        }
        // h and T_orb are the same period by two roundings (2 pi a^1.5 and the energy's):
        // without the 1e-9, a one-orbit window got 17 nodes where it had 16 now and then
        let x = h.abs() / t_orb;
        let mut n = (self.per_orbit * x - 1e-9).ceil() as usize;
        if let Some(long) = self.long {
            n = n.min(((long * x - 1e-9).ceil() as usize).max(LONG_FROM));
        }
        n.clamp(self.min, 256)
    }
}

/// A J2 arm over scalar `T` (its force law's parameters are `T` too, so trial forces inside
/// the generator can carry derivatives).
#[derive(Clone, Debug)]
pub struct J2<T: Real = f64> {
    /// The perturbing force F (radiation reaction, plus any trial force inside the generator).
    pub law: ForceLaw<T>,
    pub generator: Generator,
    pub exp: Exponential,
    /// Shell projection with targets from the law's fluxes on this arc; `None`: unprojected.
    pub proj: Option<Arc>,
    pub nodes: NodeRule,
    /// Tolerance of fixed-point iterations (max norm).
    pub fp_tol: f64,
    /// A learned field added to the generator, `V = Omega + A rho_theta` (SINFONIA-J2;
    /// `None`: the network-free map).
    pub residual: Option<std::sync::Arc<crate::maps::nn::field::ResidualField>>,
    /// With a projection: set only the angular momentum (`+lzproj`), not the shell.
    pub lz_only: bool,
}

impl J2<f64> {
    /// Parse an arm id: `j2-single`, `j2-exp1`, `j2-exp`, `j2-omega2-1`, `j2-omega2`,
    /// `j2-v0`, each optionally with `+proj`.
    ///
    /// Options for convergence studies follow a colon, comma-separated: `mid=K` (K midpoint
    /// sub-steps), `rk4=K` (K RK4 sub-steps), `rk4-per-orbit=X`, `tol=X` (converged to X), `nodes=N` (fixed
    /// node count), `per-orbit=X` (nodes per orbit), `arc=own|mid|start|picard[2|3]` (projection arc);
    /// e.g. `j2-exp:rk4=2,nodes=24+proj`.
    pub fn from_id(id: &str, law: ForceLaw<f64>) -> Result<Self> {
        // `+proj` (or `+lzproj`: the angular momentum alone) may stand before or after the
        // options
        let lz = id.contains("+lzproj");
        let id = id.replacen("+lzproj", "+proj", 1);
        let proj_suffix = id.contains("+proj");
        let id = id.replacen("+proj", "", 1);
        let id = id.as_str();
        let (base, opts) = match id.split_once(':') {
            Some((b, o)) => (b, o),
            None => (id, ""),
        };
        if id.contains(':') && opts.split(',').any(|o| o.is_empty()) {
            return Err(Error::domain(
                "arm",
                format!("{id:?}"),
                "an empty option after ':' or ',' (options are comma-separated, e.g. j2-exp:rk4=2,nodes=24)",
            ));
        }
        let mut m = Self::from_base(base, law, proj_suffix)?;
        m.lz_only = lz;
        for opt in opts.split(',').filter(|s| !s.is_empty()) {
            let bad = || {
                Error::domain("arm option", opt, "expected mid=K, rk4=K, rk4-per-orbit=X, tol=X, nodes=N, per-orbit=X or arc=own|mid|start|picard[2|3]")
            };
            let (k, v) = opt.split_once('=').ok_or_else(bad)?;
            let count = || {
                v.parse::<usize>()
                    .ok()
                    .filter(|n| (1..=256).contains(n))
                    .ok_or_else(bad)
            };
            match k {
                "mid" => m.exp = Exponential::Midpoint(count()?),
                "rk4" => m.exp = Exponential::Rk4(count()?),
                "rk4-per-orbit" => {
                    // at most 256 per orbit, like rk4=K: 1e308 would be an endless step
                    m.exp = Exponential::Rk4PerOrbit(
                        v.parse::<f64>()
                            .ok()
                            .filter(|x| *x > 0.0 && *x <= 256.0)
                            .ok_or_else(bad)?,
                    )
                }
                "tol" => {
                    m.exp = Exponential::Converged(
                        v.parse::<f64>().ok().filter(|x| *x > 0.0).ok_or_else(bad)?,
                    )
                }
                "nodes" => m.nodes.fixed = Some(count()?),
                "per-orbit" => {
                    m.nodes.per_orbit =
                        v.parse::<f64>().ok().filter(|x| *x > 0.0).ok_or_else(bad)?;
                    m.nodes.long = None;
                }
                "arc" => {
                    let arc = match v {
                        "own" => Arc::Own,
                        "mid" => Arc::Midpoint,
                        "start" => Arc::Start,
                        "picard" => Arc::Picard(1),
                        "picard2" => Arc::Picard(2),
                        "picard3" => Arc::Picard(3),
                        _ => return Err(bad()),
                    };
                    if m.proj.is_none() {
                        return Err(Error::domain(
                            "arm option",
                            opt,
                            "arc= needs a projected arm (+proj)",
                        ));
                    }
                    m.proj = Some(arc);
                }
                _ => return Err(bad()),
            }
        }
        Ok(m)
    }

    fn from_base(id: &str, law: ForceLaw<f64>, proj: bool) -> Result<Self> {
        let (base, proj) = match proj {
            true => (id, Some(Arc::Own)),
            false => (id, None),
        };
        let (generator, exp) = match base {
            "j2-single" => (Generator::Omega1, Exponential::Single),
            "j2-exp1" => (Generator::Omega1, Exponential::Midpoint1),
            "j2-exp" => (Generator::Omega1, Exponential::Rk4PerOrbit(1.0)),
            "j2-omega2-1" => (Generator::Omega12, Exponential::Midpoint1),
            "j2-omega2" => (Generator::Omega12, Exponential::Rk4PerOrbit(1.0)),
            "j2-v0" => (Generator::Zero, Exponential::Single),
            _ => return Err(Error::domain("arm", id, "unknown J2 arm")),
        };
        Ok(J2 {
            law,
            generator,
            exp,
            proj,
            nodes: CHI1_NODES,
            fp_tol: 1e-16,
            residual: None,
            lz_only: false,
        })
    }

    /// The same arm over another scalar type (parameters lifted as constants).
    pub fn lift<T: Real>(&self) -> J2<T> {
        J2 {
            law: self.law.lift(),
            generator: self.generator,
            exp: self.exp,
            proj: self.proj,
            nodes: self.nodes,
            fp_tol: self.fp_tol,
            residual: self.residual.clone(),
            lz_only: self.lz_only,
        }
    }
}

thread_local! {
    /// Per-thread warm starts of the node solves within one window: the universal anomaly of
    /// each node's last Kepler solve, its Stumpff trig and its mean-motion part (the next
    /// solve moves that part to its own state: [`Warm`]; cleared at every window start).
    static CHI: RefCell<Vec<Option<Warm>>> = const { RefCell::new(Vec::new()) };
}

/// Default tolerance of the converged exponential (max norm on the state, ~ 5 ulp at r ~ 1).
pub const DEFAULT_EXP_TOL: f64 = 1e-15;

#[inline]
fn add<T: Real>(a: &[T; 4], b: &[T; 4]) -> [T; 4] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
}
#[inline]
fn axpy<T: Real>(a: &[T; 4], s: T, b: &[T; 4]) -> [T; 4] {
    [
        a[0] + s * b[0],
        a[1] + s * b[1],
        a[2] + s * b[2],
        a[3] + s * b[3],
    ]
}
#[inline]
fn dist<T: Real>(a: &[T; 4], b: &[T; 4]) -> f64 {
    (0..4)
        .map(|i| (val(a[i]) - val(b[i])).abs())
        .fold(0.0, f64::max)
}

impl<T: Real> J2<T> {
    /// The number of Gauss nodes the map takes for a window of length h from z.
    pub fn node_count(&self, z: &[T; 4], h: T) -> usize {
        self.rule(z, h).n()
    }

    fn rule(&self, z: &[T; 4], h: T) -> std::sync::Arc<GaussRule> {
        let e = val(energy(z));
        let t_orb = period_of_energy(e).unwrap_or(val(h).abs());
        let mut nodes = self.nodes;
        // the long-window rule holds for chi1 alone, on a quasi-circular window
        let chi1_only = self.generator == Generator::Omega1 && self.proj.is_none();
        if nodes.long.is_some() && !(chi1_only && eccentricity(&vals(z)) <= LONG_E_MAX) {
            nodes.long = None;
        }
        gauss(nodes.count(val(h), t_orb))
    }

    /// `A(s_j)(w)` at the rule's nodes `s_j = h x_j`. The scalar Kepler solves start from
    /// the node's chi of the previous call in this window (states a generator apart), its
    /// mean-motion part moved to this state's.
    fn a_nodes(&self, w: &[T; 4], h: T, rule: &GaussRule) -> Result<Vec<[T; 4]>> {
        let law = &self.law;
        CHI.with(|c| {
            let mut chis = c.borrow_mut();
            if chis.len() != rule.n() {
                chis.clear();
                chis.resize(rule.n(), None);
            }
            let el = Elements::of(w);
            let mut out = Vec::with_capacity(rule.n());
            for (k, &x) in rule.nodes.iter().enumerate() {
                let (_, v, warm) = pullback_with(w, &el, h * x, chis[k], |q| law.field(q))?;
                chis[k] = Some(warm);
                out.push(v);
            }
            Ok(out)
        })
    }

    /// `chi1 = h sum_j w_j A_j`.
    fn chi1_from(a: &[[T; 4]], h: T, rule: &GaussRule) -> [T; 4] {
        let mut s = [T::zero(); 4];
        for (aj, &wj) in a.iter().zip(&rule.weights) {
            s = axpy(&s, c(wj), aj);
        }
        [s[0] * h, s[1] * h, s[2] * h, s[3] * h]
    }

    /// `Omega2(w) = h^2/2 sum_i DA_i (w_i B_i - C_i)`, `B_i = sum_j S_ij A_j`,
    /// `C_i = sum_k w_k S_ki A_k`.
    fn omega2_from(&self, w: &[T; 4], a: &[[T; 4]], h: T, rule: &GaussRule) -> Result<[T; 4]> {
        let n = rule.n();
        let lawd: ForceLaw<Dual<T>> = self.law.map(Dual::from_re);
        let mut out = [T::zero(); 4];
        for i in 0..n {
            let mut b = [T::zero(); 4];
            let mut cc = [T::zero(); 4];
            for j in 0..n {
                b = axpy(&b, c(rule.s(i, j)), &a[j]);
                cc = axpy(&cc, c(rule.weights[j] * rule.s(j, i)), &a[j]);
            }
            let wi: T = c(rule.weights[i]);
            let u = [
                wi * b[0] - cc[0],
                wi * b[1] - cc[1],
                wi * b[2] - cc[2],
                wi * b[3] - cc[3],
            ];
            // DA_i u: directional derivative of the pull-back in w along u
            let wd = [
                Dual::new(w[0], u[0]),
                Dual::new(w[1], u[1]),
                Dual::new(w[2], u[2]),
                Dual::new(w[3], u[3]),
            ];
            let (_, v) = pullback(&wd, Dual::from_re(h * rule.nodes[i]), |q| lawd.field(q))?;
            out = [
                out[0] + v[0].eps,
                out[1] + v[1].eps,
                out[2] + v[2].eps,
                out[3] + v[3].eps,
            ];
        }
        let f = h * h * 0.5;
        Ok([out[0] * f, out[1] * f, out[2] * f, out[3] * f])
    }

    /// The generator V at w, and the node values A_j(w) it was built from.
    fn v_full(&self, w: &[T; 4], h: T, rule: &GaussRule) -> Result<([T; 4], Vec<[T; 4]>)> {
        let (v, a) = self.v_analytic(w, h, rule)?;
        match &self.residual {
            None => Ok((v, a)),
            Some(f) => Ok((add(&v, &f.eval(w, h)?), a)),
        }
    }

    /// The network-free part of the generator.
    fn v_analytic(&self, w: &[T; 4], h: T, rule: &GaussRule) -> Result<([T; 4], Vec<[T; 4]>)> {
        match self.generator {
            Generator::Zero => Ok(([T::zero(); 4], Vec::new())),
            Generator::Omega1 => {
                let a = self.a_nodes(w, h, rule)?;
                Ok((Self::chi1_from(&a, h, rule), a))
            }
            Generator::Omega12 => {
                let a = self.a_nodes(w, h, rule)?;
                let v1 = Self::chi1_from(&a, h, rule);
                let v2 = self.omega2_from(w, &a, h, rule)?;
                Ok((add(&v1, &v2), a))
            }
        }
    }

    /// The interaction-picture endpoint `exp(V)(z)` of one window (before the Kepler flow
    /// and any projection): what the learned arms are distilled onto.
    pub fn ip_endpoint(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        let rule = self.rule(z, h);
        CHI.with(|c| c.borrow_mut().clear());
        let (vz, _) = self.v_full(z, h, &rule)?;
        self.exponential(z, &vz, h, &rule)
    }

    /// The generator V at w (the node solves start cold: a function of w and h alone).
    pub fn generator_at(&self, w: &[T; 4], h: T) -> Result<[T; 4]> {
        let rule = self.rule(w, h);
        CHI.with(|c| c.borrow_mut().clear());
        Ok(self.v_full(w, h, &rule)?.0)
    }

    fn v(&self, w: &[T; 4], h: T, rule: &GaussRule) -> Result<[T; 4]> {
        Ok(self.v_full(w, h, rule)?.0)
    }

    /// Time-1 flow of V from z; `vz` = V(z) already computed.
    fn exponential(&self, z: &[T; 4], vz: &[T; 4], h: T, rule: &GaussRule) -> Result<[T; 4]> {
        if self.generator == Generator::Zero && self.residual.is_none() {
            return Ok(*z);
        }
        match self.exp {
            Exponential::Single => Ok(add(z, vz)),
            Exponential::Midpoint1 => self.midpoint(z, Some(vz), 1.0, h, rule),
            Exponential::Midpoint(k) => {
                let k = k.max(1);
                let mut u = self.midpoint(z, Some(vz), 1.0 / k as f64, h, rule)?;
                for _ in 1..k {
                    u = self.midpoint(&u, None, 1.0 / k as f64, h, rule)?;
                }
                Ok(u)
            }
            Exponential::Rk4(k) => self.rk4(z, vz, k.max(1), h, rule),
            Exponential::Rk4PerOrbit(k) => {
                let e = val(energy(z));
                let t_orb = period_of_energy(e).unwrap_or(val(h).abs());
                let n = ((k * val(h).abs() / t_orb) - 1e-9).ceil().max(1.0) as usize;
                self.rk4(z, vz, n, h, rule)
            }
            Exponential::Converged(tol) => {
                let mut prev = self.rk4(z, vz, 1, h, rule)?;
                let mut k = 2;
                let mut d_prev = f64::INFINITY;
                loop {
                    let next = self.rk4(z, vz, k, h, rule)?;
                    let d = dist(&next, &prev);
                    // converged, or down to the rounding floor of k sub-steps (a random walk
                    // of ~4 ulp per sub-step), or stalled there
                    let zmax = z.iter().map(|x| val(*x).abs()).fold(0.0, f64::max);
                    let floor = 4.0 * f64::EPSILON * (k as f64).sqrt() * zmax;
                    if d <= tol.max(floor) || (d <= 1e3 * tol && d > 0.25 * d_prev) {
                        return Ok(next);
                    }
                    d_prev = d;
                    if k >= 512 {
                        return Err(Error::NoConvergence {
                            what: "converged exponential (RK4 sub-steps)".into(),
                            iters: k,
                            residual: d,
                        });
                    }
                    prev = next;
                    k *= 2;
                }
            }
        }
    }

    /// One implicit-midpoint step of size `tau`: `u = w + tau V((w+u)/2)`, by fixed point.
    fn midpoint(
        &self,
        w: &[T; 4],
        vw: Option<&[T; 4]>,
        tau: f64,
        h: T,
        rule: &GaussRule,
    ) -> Result<[T; 4]> {
        let t: T = c(tau);
        let v0 = match vw {
            Some(v) => *v,
            None => self.v(w, h, rule)?,
        };
        let mut u = axpy(w, t, &v0);
        let mut d = f64::INFINITY;
        for _ in 0..60 {
            let m = [
                (w[0] + u[0]) * 0.5,
                (w[1] + u[1]) * 0.5,
                (w[2] + u[2]) * 0.5,
                (w[3] + u[3]) * 0.5,
            ];
            let next = axpy(w, t, &self.v(&m, h, rule)?);
            d = dist(&next, &u);
            u = next;
            if d <= self.fp_tol {
                return Ok(u);
            }
        }
        // a fixed point reached to rounding (stalled a few ulp above fp_tol) is accepted
        if d <= 1e-14 {
            return Ok(u);
        }
        Err(Error::NoConvergence {
            what: "implicit-midpoint fixed point".into(),
            iters: 60,
            residual: d,
        })
    }

    /// K RK4 sub-steps of size 1/K for the autonomous field V.
    fn rk4(&self, z: &[T; 4], vz: &[T; 4], k: usize, h: T, rule: &GaussRule) -> Result<[T; 4]> {
        let tau: T = c(1.0 / k as f64);
        let half = tau * 0.5;
        let mut u = *z;
        for step in 0..k {
            let k1 = if step == 0 { *vz } else { self.v(&u, h, rule)? };
            let k2 = self.v(&axpy(&u, half, &k1), h, rule)?;
            let k3 = self.v(&axpy(&u, half, &k2), h, rule)?;
            let k4 = self.v(&axpy(&u, tau, &k3), h, rule)?;
            let sixth = tau * (1.0 / 6.0);
            for i in 0..4 {
                u[i] += sixth * (k1[i] + (k2[i] + k3[i]) * 2.0 + k4[i]);
            }
        }
        Ok(u)
    }

    /// Flux targets `(dE, dL)` integrated along the chosen arc.
    fn flux_targets(
        &self,
        z: &[T; 4],
        u: &[T; 4],
        a: &[[T; 4]],
        h: T,
        rule: &GaussRule,
        arc: Arc,
    ) -> Result<(T, T)> {
        let mut de = T::zero();
        let mut dl = T::zero();
        let mid = [
            (z[0] + u[0]) * 0.5,
            (z[1] + u[1]) * 0.5,
            (z[2] + u[2]) * 0.5,
            (z[3] + u[3]) * 0.5,
        ];
        let own = |k: usize, a: &[[T; 4]]| {
            let mut p = *z;
            for (j, aj) in a.iter().enumerate() {
                p = axpy(&p, h * rule.s(k, j), aj);
            }
            p
        };
        // the Picard arc: the field pulled back at the previous arc's nodes, k times
        let mut a2: Vec<[T; 4]> = Vec::new();
        if let Arc::Picard(iters) = arc {
            let law = &self.law;
            for _ in 0..iters {
                let prev: &[[T; 4]] = if a2.is_empty() { a } else { &a2 };
                let next = (0..rule.n())
                    .map(|k| {
                        let g = CHI.with(|c| c.borrow().get(k).copied().flatten());
                        pullback_warm(&own(k, prev), h * rule.nodes[k], g, |q| law.field(q))
                            .map(|(_, v, _)| v)
                    })
                    .collect::<Result<Vec<_>>>()?;
                a2 = next;
            }
        }
        for k in 0..rule.n() {
            let base = match arc {
                Arc::Start => *z,
                Arc::Midpoint => mid,
                Arc::Own => own(k, a),
                Arc::Picard(_) => own(k, &a2),
            };
            let g = CHI.with(|c| c.borrow().get(k).copied().flatten());
            let (q, _) = flow_warm(&base, h * rule.nodes[k], g)?;
            let (e, l) = self.law.fluxes(&q);
            let wk: T = c(rule.weights[k]);
            de += wk * e;
            dl += wk * l;
        }
        Ok((de * h, dl * h))
    }
}

impl<T: Real> WindowMap<T> for J2<T> {
    fn id(&self) -> String {
        let base = match (self.generator, self.exp) {
            (Generator::Zero, _) => "j2-v0".to_string(),
            (Generator::Omega1, Exponential::Single) => "j2-single".into(),
            (Generator::Omega1, Exponential::Midpoint1) => "j2-exp1".into(),
            (Generator::Omega1, _) => "j2-exp".into(),
            (Generator::Omega12, Exponential::Midpoint1) => "j2-omega2-1".into(),
            (Generator::Omega12, Exponential::Single) => "j2-omega2-single".into(),
            (Generator::Omega12, _) => "j2-omega2".into(),
        };
        match self.proj {
            Some(_) if self.lz_only => format!("{base}+lzproj"),
            Some(_) => format!("{base}+proj"),
            None => base,
        }
    }

    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        let rule = self.rule(z, h);
        CHI.with(|c| c.borrow_mut().clear());
        let (vz, mut a) = self.v_full(z, h, &rule)?;
        let u = self.exponential(z, &vz, h, &rule)?;
        let (w, _) = flow_chi_from(&u, h, None)?;
        match self.proj {
            None => Ok(w),
            Some(arc) => {
                if matches!(arc, Arc::Own | Arc::Picard(_))
                    && a.is_empty()
                    && self.residual.is_some()
                {
                    // a learned generator with no analytic part: the own arc of chi1 (the
                    // V = 0 control keeps the Kepler arc from z, SPEC 4)
                    a = self.a_nodes(z, h, &rule)?;
                }
                let (de, dl) = self.flux_targets(z, &u, &a, h, &rule, arc)?;
                if self.lz_only {
                    Ok(crate::physics::projection::project_lz(z, dl, &w))
                } else {
                    project_delta(z, de, dl, &w)
                }
            }
        }
    }
}

impl ArmFamily for J2<f64> {
    const PREFIX: &'static str = "j2-";
    const IDS: &'static str =
        "j2-single, j2-exp1, j2-exp, j2-omega2-1, j2-omega2, j2-v0 (each [+proj|+lzproj])";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        J2::from_id(id, *cx.law)
    }
}

impl FitArm for J2<f64> {
    type Lifted<T: Real> = J2<T>;
    fn law(&self) -> ForceLaw<f64> {
        self.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<J2<T>> {
        let mut a: J2<T> = J2::lift(self);
        a.law.drag = drag.or(a.law.drag);
        if let Some(e) = eps {
            a.law.eps = e;
        }
        Ok(a)
    }
}
