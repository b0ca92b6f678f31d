//! SIMFONIA-J1: the Taylor tower of the full field, `u + sum_{k=1..p} h^k/k! f_k(u)`.
//!
//! The tower is computed by truncated power-series arithmetic ([`crate::physics::taylor`]): the state
//! series `z(t) = sum_k z_k t^k` is built one order at a time from `(k+1) z_{k+1} =
//! [f(z(t))]_k`, with `f` = Kepler + every term of the [`ForceLaw`], and the powers of
//! `s = r^2` (`s^-3/2 .. s^-7/2`, `s^-p/2`, `s^-5/4`) by Miller's recurrence. No
//! hand-expanded derivatives. The projected variant (`+proj`) maps the endpoint onto the
//! shell `E* = E(z) + dE`, `L* = L(z) + dL`, with `(dE, dL)` the Gauss–Legendre integrals of
//! `law.fluxes` along the map's own arc, the Taylor polynomial `t -> sum_k z_k t^k`.

use crate::error::{Error, Result};
use crate::maps::registry::{ArmContext, ArmFamily, FitArm};
use crate::maps::WindowMap;
use crate::physics::projection::project_delta;
use crate::physics::quadrature::gauss;
use crate::physics::real::{val, Real};
use crate::physics::system::{Drag, ForceLaw};
use crate::physics::taylor::{horner, mul_k, pow_k, powt_k};

/// Highest supported order p.
pub const MAX_ORDER: usize = 30;
const N: usize = MAX_ORDER + 1;

/// Taylor coefficients `z_k` of the solution through `z_0 = u`, per component:
/// `c[i][k]`, `k = 0..=order` (entries above `order` are zero).
#[derive(Clone, Debug)]
pub struct TaylorCoeffs<T = f64> {
    pub c: [[T; N]; 4],
    pub order: usize,
}

impl<T: Real> TaylorCoeffs<T> {
    /// The polynomial arc `sum_k z_k t^k` at time `t` (t in units of SPEC 1).
    #[inline]
    pub fn eval(&self, t: T) -> [T; 4] {
        let p = self.order + 1;
        [
            horner(&self.c[0][..p], t),
            horner(&self.c[1][..p], t),
            horner(&self.c[2][..p], t),
            horner(&self.c[3][..p], t),
        ]
    }
}

/// Taylor coefficients of order `order` (1..=30) of the full field of `law` at `u`.
pub fn coeffs<T: Real>(law: &ForceLaw<T>, u: &[T; 4], order: usize) -> Result<TaylorCoeffs<T>> {
    if order == 0 || order > MAX_ORDER {
        return Err(Error::domain(
            "taylor order",
            order,
            &format!("must lie in 1..={MAX_ORDER}"),
        ));
    }
    if law.env.is_some() {
        // the tower below is written term by term for eps, drag and radial: an environment
        // would be silently dropped
        return Err(Error::msg(
            "Taylor coefficients (J1, J2K): the tower covers the radiation reaction, the power-law drag and the radial term; a force law with an environment term (SPEC 7) is not supported",
        ));
    }
    if u.iter().any(|v| !val(*v).is_finite()) {
        return Err(Error::NonFinite {
            t: None,
            what: format!("Taylor start z = {u:?}"),
        });
    }
    if val(u[0] * u[0] + u[1] * u[1]) == 0.0 {
        return Err(Error::domain("r", 0.0, "the Taylor tower needs r > 0"));
    }
    let zero = T::zero();
    let mut z = [[zero; N]; 4];
    for i in 0..4 {
        z[i][0] = u[i];
    }
    let rr = val(law.eps) != 0.0;
    let drag = law.drag;
    let radial = law.radial;
    // intermediate series
    let mut s = [zero; N]; // r^2
    let mut ri3 = [zero; N];
    let mut gx = [zero; N]; // x r^-3
    let mut gy = [zero; N];
    // radiation reaction
    let (mut v2, mut qv, mut qv2) = ([zero; N], [zero; N], [zero; N]);
    let (mut ri4, mut ri5, mut ri6, mut ri7) = ([zero; N], [zero; N], [zero; N], [zero; N]);
    let (mut v2ri3, mut qv2ri5, mut v2ri5, mut qv2ri7) =
        ([zero; N], [zero; N], [zero; N], [zero; N]);
    let (mut cv, mut inner, mut cq) = ([zero; N], [zero; N], [zero; N]);
    // drag and radial
    let (mut rp, mut rad) = ([zero; N], [zero; N]);
    let dp = drag.map(|d| d.p * -0.5).unwrap_or(zero);
    for k in 0..order {
        let [x, y, vx, vy] = &z;
        s[k] = mul_k(x, x, k) + mul_k(y, y, k);
        if k == 0 && !(val(s[0]) > 0.0) {
            return Err(Error::domain(
                "r",
                val(s[0]).sqrt(),
                "the Taylor tower needs r > 0",
            ));
        }
        ri3[k] = pow_k(&s, -1.5, &ri3, k);
        gx[k] = mul_k(x, &ri3, k);
        gy[k] = mul_k(y, &ri3, k);
        let mut ax = -gx[k];
        let mut ay = -gy[k];
        if rr {
            v2[k] = mul_k(vx, vx, k) + mul_k(vy, vy, k);
            qv[k] = mul_k(x, vx, k) + mul_k(y, vy, k);
            qv2[k] = mul_k(&qv, &qv, k);
            ri4[k] = pow_k(&s, -2.0, &ri4, k);
            ri5[k] = pow_k(&s, -2.5, &ri5, k);
            ri6[k] = pow_k(&s, -3.0, &ri6, k);
            ri7[k] = pow_k(&s, -3.5, &ri7, k);
            v2ri3[k] = mul_k(&v2, &ri3, k);
            qv2ri5[k] = mul_k(&qv2, &ri5, k);
            v2ri5[k] = mul_k(&v2, &ri5, k);
            qv2ri7[k] = mul_k(&qv2, &ri7, k);
            // (16/5 r^-4 - 48/5 v^2 r^-3 + 24 (q.v)^2 r^-5)
            cv[k] = ri4[k] * 3.2 - v2ri3[k] * 9.6 + qv2ri5[k] * 24.0;
            // (q.v) (16/15 r^-6 + 144/5 v^2 r^-5 - 40 (q.v)^2 r^-7)
            inner[k] = ri6[k] * (16.0 / 15.0) + v2ri5[k] * 28.8 - qv2ri7[k] * 40.0;
            cq[k] = mul_k(&qv, &inner, k);
            ax += law.eps * (mul_k(&cv, vx, k) + mul_k(&cq, x, k));
            ay += law.eps * (mul_k(&cv, vy, k) + mul_k(&cq, y, k));
        }
        if let Some(d) = drag {
            // -kappa r^-p v
            rp[k] = powt_k(&s, dp, &rp, k);
            ax -= d.kappa * mul_k(&rp, vx, k);
            ay -= d.kappa * mul_k(&rp, vy, k);
        }
        if let Some(beta) = radial {
            // -beta r^-5/2 q
            rad[k] = pow_k(&s, -1.25, &rad, k);
            ax -= beta * mul_k(&rad, x, k);
            ay -= beta * mul_k(&rad, y, k);
        }
        let kk = (k + 1) as f64;
        let f = [vx[k], vy[k], ax, ay];
        for i in 0..4 {
            z[i][k + 1] = f[i] / kk;
        }
    }
    if z.iter().any(|row| row.iter().any(|v| !val(*v).is_finite())) {
        return Err(Error::NonFinite {
            t: None,
            what: format!("Taylor coefficients from z = {u:?}"),
        });
    }
    Ok(TaylorCoeffs { c: z, order })
}

/// Taylor flow of the full field over `h` in `substeps` equal steps of order `order`
/// (a high-order reference: order ~20, a few substeps at T_isco).
pub fn taylor_flow<T: Real>(
    law: &ForceLaw<T>,
    z: &[T; 4],
    h: T,
    order: usize,
    substeps: usize,
) -> Result<[T; 4]> {
    if !val(h).is_finite() || substeps == 0 {
        return Err(Error::domain(
            "taylor step",
            val(h),
            "h must be finite and substeps >= 1",
        ));
    }
    let dt = h / substeps as f64;
    let mut w = *z;
    for _ in 0..substeps {
        w = coeffs(law, &w, order)?.eval(dt);
    }
    Ok(w)
}

/// Number of Gauss–Legendre nodes for flux targets over a window `h`: 8 up to 0.1 time
/// units (T_isco = 0.0923), then 8 per further 0.1, at most 256.
pub fn target_nodes(h: f64) -> usize {
    ((8.0 * (h.abs() / 0.1).ceil()) as usize).clamp(8, 256)
}

/// Flux targets `(dE, dL) = int_0^h law.fluxes(arc(t)) dt` by an `n`-node Gauss rule.
pub fn arc_targets<T: Real>(
    law: &ForceLaw<T>,
    arc: impl Fn(T) -> [T; 4],
    h: T,
    n: usize,
) -> (T, T) {
    let g = gauss(n);
    let (mut de, mut dl) = (T::zero(), T::zero());
    for (&s, &w) in g.nodes.iter().zip(&g.weights) {
        let (e, l) = law.fluxes(&arc(h * s));
        de += e * w;
        dl += l * w;
    }
    (de * h, dl * h)
}

/// The J1 Taylor-tower map of order `order` (1..=[`MAX_ORDER`]), optionally shell-projected. Generic
/// over [`Real`]: with dual-number law parameters a chain carries their derivatives.
#[derive(Clone, Debug)]
pub struct Taylor<T = f64> {
    pub law: ForceLaw<T>,
    pub order: usize,
    pub proj: bool,
}

impl<T: Real> Taylor<T> {
    pub fn new(law: ForceLaw<T>, order: usize, proj: bool) -> Self {
        Self { law, order, proj }
    }
}

/// Projected Taylor endpoint: `w` mapped onto the shell `E(z) + dE`, `L(z) + dL` with flux
/// targets along the polynomial arc of `tc` over `[0, h]`.
pub fn project_on_arc<T: Real>(
    law: &ForceLaw<T>,
    z: &[T; 4],
    tc: &TaylorCoeffs<T>,
    w: &[T; 4],
    h: T,
) -> Result<[T; 4]> {
    let (de, dl) = arc_targets(law, |t| tc.eval(t), h, target_nodes(val(h)));
    project_delta(z, de, dl, w)
}

impl<T: Real> WindowMap<T> for Taylor<T> {
    fn id(&self) -> String {
        format!(
            "j1-taylor{}{}",
            self.order,
            if self.proj { "+proj" } else { "" }
        )
    }

    fn step(&self, z: &[T; 4], h: T) -> Result<[T; 4]> {
        if !val(h).is_finite() {
            return Err(Error::domain("h", val(h), "window length must be finite"));
        }
        let tc = coeffs(&self.law, z, self.order)?;
        let w = tc.eval(h);
        if !self.proj {
            return Ok(w);
        }
        project_on_arc(&self.law, z, &tc, &w, h)
    }
}

impl ArmFamily for Taylor<f64> {
    const PREFIX: &'static str = "j1-taylor";
    const IDS: &'static str = "j1-taylor<p>[+proj]";
    fn parse_id(id: &str, cx: &ArmContext<'_>) -> Result<Self> {
        from_id(id, cx.law)
    }
}

impl FitArm for Taylor<f64> {
    type Lifted<T: Real> = Taylor<T>;
    fn law(&self) -> ForceLaw<f64> {
        self.law
    }
    fn lift_with<T: Real>(&self, drag: Option<Drag<T>>, eps: Option<T>) -> Result<Taylor<T>> {
        let mut law: ForceLaw<T> = self.law.lift();
        law.drag = drag.or(law.drag);
        if let Some(e) = eps {
            law.eps = e;
        }
        Ok(Taylor::new(law, self.order, self.proj))
    }
}

/// `j1-taylor<p>[+proj]`.
pub fn from_id(id: &str, law: &ForceLaw<f64>) -> Result<Taylor> {
    let (base, proj) = match id.strip_suffix("+proj") {
        Some(b) => (b, true),
        None => (id, false),
    };
    let order = base
        .strip_prefix("j1-taylor")
        .and_then(|p| p.parse::<usize>().ok())
        .filter(|p| (1..=MAX_ORDER).contains(p))
        .ok_or_else(|| {
            Error::domain(
                "arm",
                id,
                &format!("expected j1-taylor<p> with 1 <= p <= {MAX_ORDER}, e.g. j1-taylor7+proj"),
            )
        })?;
    Ok(Taylor {
        law: *law,
        order,
        proj,
    })
}
