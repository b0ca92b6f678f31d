//! SINFONIA-J2C: a J2 map with a fitted per-window correction in the semi-major axis alone
//! (issue 31.3, the cheap accurate map).
//!
//! On a quasi-circular inspiral every window starts on (nearly) the same one-parameter family
//! of states: the circular orbit of semi-major axis `a` with its radiation-reaction infall,
//! rotated. The J2 map is exactly rotation-equivariant, so its interaction-picture defect
//! `W_true(z, h) - u_map(z, h)` (the truth's endpoint pulled back by the Kepler flow, less the
//! map's `exp(V)(z)`), written in the frame `(q^, theta^)` of `z`, is a smooth function of
//! `a` alone. That function is tabulated here once per arm, on a panel of quasi-circular
//! states with exact one-window targets (`maps::nn::train::w_true`, the learned maps'
//! reference), and fitted per component by Chebyshev polynomials in `ln a` on
//! [`SEGMENTS`]-wide pieces. The map is then `PhiK_h(exp(V)(z) + R(z) c(a) (eps / eps0)^2)`:
//! one polynomial per component and window on top of the base map. The fit is a
//! deterministic function of the system, the law, the window rule and the options (no
//! weights file: rebuilding the arm is its training command).
//!
//! Measured on the paper's span (`examples/cheap_map_study.rs`, `bench --frontier`): the
//! single-exponential base `z + chi1` per orbit, 91 rad off uncorrected, ends 6e-7 rad off
//! the truth; `j2-exp` per orbit goes from 1.39e-3 rad to 2.5e-8 rad (the truth's own
//! floor is 4.2e-8). The base map's cost is the whole cost.
//!
//! What it does not know, by construction:
//! - **Other forces than the fitted law.** The defect of the base map is quadratic in the
//!   perturbing field (the missing `Omega2` and, for `base=single`, the exponential's second
//!   order), so it is scaled by `(eps / eps0)^2` for a fitted coupling, and a trial drag
//!   inside the generator adds cross terms the table does not hold: with `base=single` they
//!   are of the order of the drag's share of the field times the uncorrected error (large);
//!   with `base=exp` of that share times 1.4e-3 rad. The model-error budget (issue 30) measures
//!   what they cost at an injection, and the auto ladder admits a rung only on that budget.
//! - **Eccentric windows.** The panel is quasi-circular: a window that starts with `e >`
//!   [`E_MAX`] or outside the fitted range of `a` is refused with the value, not mapped.

use crate::error::{Error, Result};
use crate::maps::j2::J2;
use crate::maps::nn::secular::quasi_circular;
use crate::maps::nn::train::w_true;
use crate::maps::registry::{ArmContext, ArmFamily, FitArm};
use crate::maps::{WindowMap, WindowRule};
use crate::physics::kepler::flow_chi_from;
use crate::physics::real::{val, vals, Real};
use crate::physics::system::{eccentricity, semi_major, Drag, ForceLaw, State, System};
use nalgebra::{DMatrix, DVector};
use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

/// Width of one fitted piece in `ln a`.
pub const SEGMENTS: f64 = 0.25;
/// Default Chebyshev degree per piece.
pub const DEG: usize = 10;
/// Panel states per piece (least squares over 3x the coefficients).
pub const PER_SEGMENT: usize = 33;
/// Largest eccentricity of a window start the correction accepts.
pub const E_MAX: f64 = 1e-3;
/// Top of the fitted range in `a` (units of r0; an inspiral starts at 1).
pub const A_TOP: f64 = 1.02;
/// The drag response's difference step, in units of the law's eps: small enough that the
/// central differences' cubic error, `(kappa / eps)^2` relative, is 1e-4, large enough that
/// the second difference stands 1e4 above the one-window reference's rounding.
pub const KAPPA_REF: f64 = 1e-2;

/// The fitted correction: per piece, four Chebyshev series in `ln a`.
#[derive(Debug)]
pub struct Correction {
    /// Piece edges in `ln a`, ascending.
    pub edges: Vec<f64>,
    /// `vacuum[piece][component]`: Chebyshev coefficients of the defect under the law
    /// without drag, `D0(a)`.
    pub vacuum: Vec<[Vec<f64>; 4]>,
    /// The drag's linear response `dD/dkappa = a^-p (C0(a) + p C1(a) + p^2 C2(a))`, from
    /// central differences at p = 0 and +-1: a drag `(kappa, p)` adds `kappa (eps / eps0)`
    /// times it. On a quasi-circular window `r ~ a`, so `a^-p` carries most of the radial
    /// power; the rest is the window's own inspiral (`p da/a ~ 1e-3 p` relative), which the
    /// quadratic in p holds.
    pub cross: [Vec<[Vec<f64>; 4]>; 3],
    /// The quadratic response `X2(a) = d^2 D / dkappa^2 / 2`: adds `kappa^2 a^-2p X2(a)`.
    pub quad: Vec<[Vec<f64>; 4]>,
    /// The coupling the panel was solved at.
    pub eps0: f64,
    /// Per piece, the largest relative fit residual over its panel states (per component,
    /// of that component's largest defect there). On the paper's system with `base=single`
    /// per orbit: 1e-11 .. 6e-9 from a = 0.12 up, 1e-6 at a ~ 0.1 and 3e-3 in the last
    /// piece above the ISCO, where the base map's defect reaches 10 (velocity units): the
    /// strong-field end is where a per-orbit map stops being a small correction of Kepler.
    pub residual: Vec<f64>,
    /// The largest relative fit residual of the drag's linear response over the pieces
    /// above a = 0.5.
    pub drag_residual: f64,
}

/// Per-piece residuals printed as `1.2e-9 3.4e-9 ...`.
pub struct Residuals<'a>(pub &'a [f64]);

impl std::fmt::Display for Residuals<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (i, r) in self.0.iter().enumerate() {
            if i > 0 {
                write!(f, " ")?;
            }
            write!(f, "{r:.1e}")?;
        }
        Ok(())
    }
}

impl Correction {
    /// The largest relative fit residual over the pieces that reach above `a_min`.
    pub fn fit_residual_above(&self, a_min: f64) -> f64 {
        let x = a_min.ln();
        self.residual
            .iter()
            .enumerate()
            .filter(|(p, _)| self.edges[p + 1] > x)
            .map(|(_, r)| *r)
            .fold(0.0, f64::max)
    }
}

impl Correction {
    /// Fit the defect of `base` (over `law`, windows by `rule`) on quasi-circular states from
    /// the system's ISCO radius to [`A_TOP`], with its linear and quadratic response to a
    /// drag (central differences at `kappa = +-` [`KAPPA_REF`]` eps`, `p = 0`).
    pub fn fit(
        sys: &System,
        law: &ForceLaw<f64>,
        rule: &WindowRule,
        base: &J2<f64>,
        deg: usize,
    ) -> Result<Correction> {
        let (lo, hi) = (sys.r_isco.ln(), A_TOP.ln());
        let pieces = ((hi - lo) / SEGMENTS).ceil().max(1.0) as usize;
        let edges: Vec<f64> = (0..=pieces)
            .map(|i| lo + (hi - lo) * i as f64 / pieces as f64)
            .collect();
        if law.env.is_some() {
            return Err(Error::msg(
                "j2c: the correction is fitted to the radiation reaction and the power-law drag only; a force law with an environment term (SPEC 7) has no correction (use j2 or the DOP853 truth)",
            ));
        }
        let npts = PER_SEGMENT.max(3 * (deg + 1));
        let law0 = ForceLaw { drag: None, ..*law };
        let kref = KAPPA_REF * law.eps.abs().max(f64::MIN_POSITIVE);
        let with = |k: f64, p: f64| -> Result<(ForceLaw<f64>, J2<f64>)> {
            let l = ForceLaw {
                drag: Some(Drag { kappa: k, p }),
                ..law0
            };
            let mut b = base.clone();
            b.law = l;
            Ok((l, b))
        };
        let mut b0 = base.clone();
        b0.law = law0;
        // (kappa, p) = (+-kref, 0), (+-kref, 1), (+-kref, -1)
        let drags: Vec<(ForceLaw<f64>, J2<f64>)> = [
            (1.0, 0.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, 1.0),
            (1.0, -1.0),
            (-1.0, -1.0),
        ]
        .iter()
        .map(|&(sk, p)| with(sk * kref, p))
        .collect::<Result<_>>()?;
        let defect = |l: &ForceLaw<f64>, b: &J2<f64>, z: &State, h: f64| -> Result<[f64; 4]> {
            let wt = w_true(l, z, h)?;
            let u = b.ip_endpoint(z, h)?;
            let d = [wt[0] - u[0], wt[1] - u[1], wt[2] - u[2], wt[3] - u[3]];
            Ok(in_frame(z, &d))
        };
        let mut terms: [Vec<[Vec<f64>; 4]>; 5] = Default::default();
        let mut residual = Vec::with_capacity(pieces);
        let mut drag_residual = 0.0f64;
        // pieces from the top down: near the ISCO a long window can throw the base map off
        // its orbit; the fitted range then ends above the first piece that fails
        let mut lowest = pieces;
        for p in (0..pieces).rev() {
            let (x0, x1) = (edges[p], edges[p + 1]);
            let point = |i: usize| -> Result<(Vec<f64>, [[f64; 4]; 5])> {
                // Chebyshev points of the piece (no Runge at its ends), golden-angle turns
                let t = (std::f64::consts::PI * (i as f64 + 0.5) / npts as f64).cos();
                let x = 0.5 * (x0 + x1) + 0.5 * (x1 - x0) * t;
                let z = quasi_circular(sys, x.exp(), 2.399_963_229_728_653 * (p * npts + i) as f64);
                let h = rule.h(&z)?;
                let d0 = defect(&law0, &b0, &z, h)?;
                // each drag's panel state carries that drag's own infall, da/dt = -2 kappa
                // a^(1-p), as the inspiral it models does
                let dd: Vec<[f64; 4]> = drags
                    .iter()
                    .map(|(l, b)| {
                        let d = l.drag.expect("a drag panel");
                        let a = semi_major(&z);
                        let dv = -2.0 * d.kappa * a.powf(1.0 - d.p);
                        let r = (z[0] * z[0] + z[1] * z[1]).sqrt();
                        let zd = [z[0], z[1], z[2] + dv * z[0] / r, z[3] + dv * z[1] / r];
                        defect(l, b, &zd, h)
                    })
                    .collect::<Result<_>>()?;
                let a = semi_major(&z);
                // the linear response at p = 0, 1, -1, with its a^-p taken out
                let lin = |j: usize, f: f64| -> [f64; 4] {
                    std::array::from_fn(|k| f * (dd[j][k] - dd[j + 1][k]) / (2.0 * kref))
                };
                let (c0, cp, cm) = (lin(0, 1.0), lin(2, a), lin(4, 1.0 / a));
                let y0 = d0;
                let y1: [f64; 4] = std::array::from_fn(|k| {
                    (dd[0][k] + dd[1][k] - 2.0 * d0[k]) / (2.0 * kref * kref)
                });
                let y2 = c0;
                let y3: [f64; 4] = std::array::from_fn(|k| 0.5 * (cp[k] - cm[k]));
                let y4: [f64; 4] = std::array::from_fn(|k| 0.5 * (cp[k] + cm[k]) - c0[k]);
                Ok((chebyshev(local(a.ln(), x0, x1), deg), [y0, y1, y2, y3, y4]))
            };
            let pts = match (0..npts).map(point).collect::<Result<Vec<_>>>() {
                Ok(v) => v,
                Err(e) if lowest == pieces => return Err(e),
                Err(_) => break,
            };
            lowest = p;
            let rows: Vec<Vec<f64>> = pts.iter().map(|(r, _)| r.clone()).collect();
            let ys: [Vec<[f64; 4]>; 5] =
                std::array::from_fn(|t| pts.iter().map(|(_, y)| y[t]).collect());
            let a = DMatrix::from_fn(npts, deg + 1, |i, j| rows[i][j]);
            let svd = a.clone().svd(true, true);
            for (term, y_term) in ys.iter().enumerate() {
                let mut piece: [Vec<f64>; 4] = Default::default();
                let mut worst = 0.0f64;
                for (k, slot) in piece.iter_mut().enumerate() {
                    let y = DVector::from_fn(npts, |i, _| y_term[i][k]);
                    let x = svd.solve(&y, 1e-14).map_err(|e| {
                        Error::msg(format!("j2c: the correction's fit failed: {e}"))
                    })?;
                    let scale = y.amax();
                    if scale > 0.0 {
                        worst = worst.max((&a * &x - &y).amax() / scale);
                    }
                    *slot = x.iter().copied().collect();
                }
                match term {
                    0 => residual.push(worst),
                    2 if x1 > (0.5f64).ln() => drag_residual = drag_residual.max(worst),
                    _ => {}
                }
                terms[term].push(piece);
            }
        }
        // the pieces were fitted top down
        for t in terms.iter_mut() {
            t.reverse();
        }
        residual.reverse();
        let [vacuum, quad, c0, c1, c2] = terms;
        Ok(Correction {
            edges: edges[lowest..].to_vec(),
            vacuum,
            cross: [c0, c1, c2],
            quad,
            eps0: law.eps,
            residual,
            drag_residual,
        })
    }

    /// The correction in z's frame at semi-major axis `a` (any scalar type), for coupling
    /// `eps` and an optional power-law drag.
    fn at<T: Real>(&self, a: T, eps: T, drag: Option<&Drag<T>>) -> Result<[T; 4]> {
        let x = a.ln();
        let xv = val(x);
        let (lo, hi) = (self.edges[0], *self.edges.last().unwrap());
        if !(xv >= lo && xv <= hi) {
            return Err(Error::domain(
                "j2c window start: semi-major axis",
                val(a),
                &format!(
                    "outside the correction's fitted range {:.4} ..= {:.4} (units of r0)",
                    lo.exp(),
                    hi.exp()
                ),
            ));
        }
        let p = (self.edges.partition_point(|&e| e <= xv).max(1) - 1).min(self.vacuum.len() - 1);
        let u = local_t(x, self.edges[p], self.edges[p + 1]);
        let r = eps * (1.0 / self.eps0);
        let mut out = [T::zero(); 4];
        for (k, o) in out.iter_mut().enumerate() {
            *o = clenshaw(&self.vacuum[p][k], u) * (r * r);
        }
        if let Some(d) = drag {
            // kappa a^-p = kappa exp(-p ln a)
            let g = d.kappa * (-(d.p * x)).exp();
            let gr = g * r;
            for (k, o) in out.iter_mut().enumerate() {
                let c = clenshaw(&self.cross[0][p][k], u)
                    + (clenshaw(&self.cross[1][p][k], u) + clenshaw(&self.cross[2][p][k], u) * d.p)
                        * d.p;
                *o += c * gr + clenshaw(&self.quad[p][k], u) * (g * g);
            }
        }
        Ok(out)
    }
}

fn local(x: f64, x0: f64, x1: f64) -> f64 {
    (2.0 * x - x0 - x1) / (x1 - x0)
}

fn local_t<T: Real>(x: T, x0: f64, x1: f64) -> T {
    (x * 2.0 - x0 - x1) * (1.0 / (x1 - x0))
}

fn chebyshev(u: f64, deg: usize) -> Vec<f64> {
    let mut b = vec![1.0, u];
    while b.len() < deg + 1 {
        let n = b.len();
        b.push(2.0 * u * b[n - 1] - b[n - 2]);
    }
    b.truncate(deg + 1);
    b
}

/// `sum_k c_k T_k(u)` by Clenshaw's recurrence.
fn clenshaw<T: Real>(coef: &[f64], u: T) -> T {
    let (mut b1, mut b2) = (T::zero(), T::zero());
    for &ck in coef.iter().skip(1).rev() {
        let b0 = u * b1 * 2.0 - b2 + ck;
        b2 = b1;
        b1 = b0;
    }
    u * b1 - b2 + coef[0]
}

/// A state increment's components in the frame of z: position along q^ and theta^, then
/// velocity along q^ and theta^.
fn in_frame(z: &State, d: &State) -> [f64; 4] {
    let r = (z[0] * z[0] + z[1] * z[1]).sqrt();
    let (q, t) = ([z[0] / r, z[1] / r], [-z[1] / r, z[0] / r]);
    [
        d[0] * q[0] + d[1] * q[1],
        d[0] * t[0] + d[1] * t[1],
        d[2] * q[0] + d[3] * q[1],
        d[2] * t[0] + d[3] * t[1],
    ]
}

/// The fitted corrections, once per (system, law, rule, base, degree) in the process: the
/// likelihood builds its arm many times (a campaign per injection, the ladder per rung).
fn cached(
    sys: &System,
    law: &ForceLaw<f64>,
    rule: &WindowRule,
    base: &J2<f64>,
    base_id: &str,
    deg: usize,
) -> Result<Arc<Correction>> {
    static CACHE: OnceLock<Mutex<HashMap<String, Arc<Correction>>>> = OnceLock::new();
    let key = format!("{sys:?}|{law:?}|{rule:?}|{base_id}|{deg}");
    let cache = CACHE.get_or_init(|| Mutex::new(HashMap::new()));
    if let Some(c) = cache
        .lock()
        .map_err(|_| Error::msg("j2c cache poisoned"))?
        .get(&key)
    {
        return Ok(c.clone());
    }
    let c = Arc::new(Correction::fit(sys, law, rule, base, deg)?);
    cache
        .lock()
        .map_err(|_| Error::msg("j2c cache poisoned"))?
        .insert(key, c.clone());
    Ok(c)
}

/// The corrected map over scalar `T`.
#[derive(Clone, Debug)]
pub struct J2c<T: Real = f64> {
    pub base: J2<T>,
    /// The base's id (`j2-single`, `j2-exp`, ...).
    pub base_id: String,
    pub deg: usize,
    pub corr: Arc<Correction>,
}

impl J2c<f64> {
    /// `j2c[:base=single|exp|omega2|v0,deg=N]` (default base `single`, degree [`DEG`]).
    pub fn from_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        let opts = match id.strip_prefix("j2c") {
            Some("") => "",
            Some(rest) => rest
                .strip_prefix(':')
                .filter(|o| !o.is_empty())
                .ok_or_else(|| Error::domain("arm", id, "expected j2c or j2c:base=B,deg=N"))?,
            None => return Err(Error::domain("arm", id, "not a j2c id")),
        };
        let mut base_id = "j2-single".to_string();
        let mut deg = DEG;
        if !opts.is_empty() {
            for o in opts.split(',') {
                if o.is_empty() {
                    return Err(Error::domain("arm", id, "an empty option after ':' or ','"));
                }
                let bad = || {
                    Error::domain(
                        "j2c option",
                        o,
                        "expected base=single|exp|omega2|v0 or deg=N (2 ..= 24)",
                    )
                };
                match o.split_once('=').ok_or_else(bad)? {
                    ("base", b @ ("single" | "exp" | "omega2" | "v0")) => {
                        base_id = format!("j2-{b}")
                    }
                    ("deg", v) => {
                        deg = v
                            .parse::<usize>()
                            .ok()
                            .filter(|d| (2..=24).contains(d))
                            .ok_or_else(bad)?
                    }
                    _ => return Err(bad()),
                }
            }
        }
        let base = J2::from_id(&base_id, *cx.law)?;
        let corr = cached(cx.sys, cx.law, cx.rule, &base, &base_id, deg)?;
        Ok(J2c {
            base,
            base_id,
            deg,
            corr,
        })
    }
}

impl<T: Real> WindowMap<T> for J2c<T> {
    fn id(&self) -> String {
        if self.base_id == "j2-single" && self.deg == DEG {
            "j2c".into()
        } else {
            format!(
                "j2c:base={},deg={}",
                self.base_id.trim_start_matches("j2-"),
                self.deg
            )
        }
    }

    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        let zv = vals(z);
        let e = eccentricity(&zv);
        if !(e <= E_MAX) {
            return Err(Error::domain(
                "j2c window start: eccentricity",
                e,
                &format!("the correction is fitted on quasi-circular states (e <= {E_MAX:e})"),
            ));
        }
        if self.base.law.env.is_some() {
            return Err(Error::msg(
                "j2c: the correction covers the radiation reaction and the power-law drag only, not an environment term (SPEC 7)",
            ));
        }
        let u = self.base.ip_endpoint(z, h)?;
        let d = self.corr.at(
            semi_major(z),
            self.base.law.eps,
            self.base.law.drag.as_ref(),
        )?;
        let rr = (z[0] * z[0] + z[1] * z[1]).sqrt();
        let (q0, q1) = (z[0] / rr, z[1] / rr);
        let du = [
            d[0] * q0 - d[1] * q1,
            d[0] * q1 + d[1] * q0,
            d[2] * q0 - d[3] * q1,
            d[2] * q1 + d[3] * q0,
        ];
        let u = [u[0] + du[0], u[1] + du[1], u[2] + du[2], u[3] + du[3]];
        Ok(flow_chi_from(&u, h, None)?.0)
    }
}

impl ArmFamily for J2c<f64> {
    const PREFIX: &'static str = "j2c";
    const IDS: &'static str = "j2c[:base=single|exp|omega2|v0,deg=N]";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        J2c::from_id(id, cx)
    }
}

impl FitArm for J2c<f64> {
    type Lifted<T: Real> = J2c<T>;
    fn law(&self) -> ForceLaw<f64> {
        self.base.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<J2c<T>> {
        Ok(J2c {
            base: self.base.lift_with(drag, eps)?,
            base_id: self.base_id.clone(),
            deg: self.deg,
            corr: self.corr.clone(),
        })
    }
}
