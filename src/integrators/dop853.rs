//! DOP853: the explicit Runge–Kutta 8(5,3) pair of Dormand & Prince as in Hairer, Nørsett &
//! Wanner, *Solving ODEs I* (2nd ed.), with Hairer's step-size control (error estimate
//! combining the 5th- and 3rd-order embedded estimates) and his 7th-order dense output
//! (`contd8`, three extra stages per step). Coefficients transcribed from Hairer's published
//! tables. Forward integration only (`t_end >= t0`), 4-dimensional states.

#![allow(clippy::excessive_precision)] // coefficients as published

use crate::error::{Error, Result};
use crate::physics::real::{val, vals, Real};

// Nodes.
const C2: f64 = 0.526001519587677318785587544488e-01;
const C3: f64 = 0.789002279381515978178381316732e-01;
const C4: f64 = 0.118350341907227396726757197510e+00;
const C5: f64 = 0.281649658092772603273242802490e+00;
const C6: f64 = 0.333333333333333333333333333333e+00;
const C7: f64 = 0.25e+00;
const C8: f64 = 0.307692307692307692307692307692e+00;
const C9: f64 = 0.651282051282051282051282051282e+00;
const C10: f64 = 0.6e+00;
const C11: f64 = 0.857142857142857142857142857142e+00;
const C14: f64 = 0.1e+00;
const C15: f64 = 0.2e+00;
const C16: f64 = 0.777777777777777777777777777778e+00;

// 8th-order weights.
const B1: f64 = 5.42937341165687622380535766363e-2;
const B6: f64 = 4.45031289275240888144113950566e0;
const B7: f64 = 1.89151789931450038304281599044e0;
const B8: f64 = -5.8012039600105847814672114227e0;
const B9: f64 = 3.1116436695781989440891606237e-1;
const B10: f64 = -1.52160949662516078556178806805e-1;
const B11: f64 = 2.01365400804030348374776537501e-1;
const B12: f64 = 4.47106157277725905176885569043e-2;

// 3rd-order error weights (bhh) and 5th-order error weights (er).
const BHH1: f64 = 0.244094488188976377952755905512e+00;
const BHH2: f64 = 0.733846688281611857341361741547e+00;
const BHH3: f64 = 0.220588235294117647058823529412e-01;
const ER1: f64 = 0.1312004499419488073250102996e-01;
const ER6: f64 = -0.1225156446376204440720569753e+01;
const ER7: f64 = -0.4957589496572501915214079952e+00;
const ER8: f64 = 0.1664377182454986536961530415e+01;
const ER9: f64 = -0.3503288487499736816886487290e+00;
const ER10: f64 = 0.3341791187130174790297318841e+00;
const ER11: f64 = 0.8192320648511571246570742613e-01;
const ER12: f64 = -0.2235530786388629525884427845e-01;

// Stage matrix.
const A21: f64 = 5.26001519587677318785587544488e-2;
const A31: f64 = 1.97250569845378994544595329183e-2;
const A32: f64 = 5.91751709536136983633785987549e-2;
const A41: f64 = 2.95875854768068491816892993775e-2;
const A43: f64 = 8.87627564304205475450678981324e-2;
const A51: f64 = 2.41365134159266685502369798665e-1;
const A53: f64 = -8.84549479328286085344864962717e-1;
const A54: f64 = 9.24834003261792003115737966543e-1;
const A61: f64 = 3.7037037037037037037037037037e-2;
const A64: f64 = 1.70828608729473871279604482173e-1;
const A65: f64 = 1.25467687566822425016691814123e-1;
const A71: f64 = 3.7109375e-2;
const A74: f64 = 1.70252211019544039314978060272e-1;
const A75: f64 = 6.02165389804559606850219397283e-2;
const A76: f64 = -1.7578125e-2;
const A81: f64 = 3.70920001185047927108779319836e-2;
const A84: f64 = 1.70383925712239993810214054705e-1;
const A85: f64 = 1.07262030446373284651809199168e-1;
const A86: f64 = -1.53194377486244017527936158236e-2;
const A87: f64 = 8.27378916381402288758473766002e-3;
const A91: f64 = 6.24110958716075717114429577812e-1;
const A94: f64 = -3.36089262944694129406857109825e0;
const A95: f64 = -8.68219346841726006818189891453e-1;
const A96: f64 = 2.75920996994467083049415600797e1;
const A97: f64 = 2.01540675504778934086186788979e1;
const A98: f64 = -4.34898841810699588477366255144e1;
const A101: f64 = 4.77662536438264365890433908527e-1;
const A104: f64 = -2.48811461997166764192642586468e0;
const A105: f64 = -5.90290826836842996371446475743e-1;
const A106: f64 = 2.12300514481811942347288949897e1;
const A107: f64 = 1.52792336328824235832596922938e1;
const A108: f64 = -3.32882109689848629194453265587e1;
const A109: f64 = -2.03312017085086261358222928593e-2;
const A111: f64 = -9.3714243008598732571704021658e-1;
const A114: f64 = 5.18637242884406370830023853209e0;
const A115: f64 = 1.09143734899672957818500254654e0;
const A116: f64 = -8.14978701074692612513997267357e0;
const A117: f64 = -1.85200656599969598641566180701e1;
const A118: f64 = 2.27394870993505042818970056734e1;
const A119: f64 = 2.49360555267965238987089396762e0;
const A1110: f64 = -3.0467644718982195003823669022e0;
const A121: f64 = 2.27331014751653820792359768449e0;
const A124: f64 = -1.05344954667372501984066689879e1;
const A125: f64 = -2.00087205822486249909675718444e0;
const A126: f64 = -1.79589318631187989172765950534e1;
const A127: f64 = 2.79488845294199600508499808837e1;
const A128: f64 = -2.85899827713502369474065508674e0;
const A129: f64 = -8.87285693353062954433549289258e0;
const A1210: f64 = 1.23605671757943030647266201528e1;
const A1211: f64 = 6.43392746015763530355970484046e-1;
// Extra stages for the dense output.
const A141: f64 = 5.61675022830479523392909219681e-2;
const A147: f64 = 2.53500210216624811088794765333e-1;
const A148: f64 = -2.46239037470802489917441475441e-1;
const A149: f64 = -1.24191423263816360469010140626e-1;
const A1410: f64 = 1.5329179827876569731206322685e-1;
const A1411: f64 = 8.20105229563468988491666602057e-3;
const A1412: f64 = 7.56789766054569976138603589584e-3;
const A1413: f64 = -8.298e-3;
const A151: f64 = 3.18346481635021405060768473261e-2;
const A156: f64 = 2.83009096723667755288322961402e-2;
const A157: f64 = 5.35419883074385676223797384372e-2;
const A158: f64 = -5.49237485713909884646569340306e-2;
const A1511: f64 = -1.08347328697249322858509316994e-4;
const A1512: f64 = 3.82571090835658412954920192323e-4;
const A1513: f64 = -3.40465008687404560802977114492e-4;
const A1514: f64 = 1.41312443674632500278074618366e-1;
const A161: f64 = -4.28896301583791923408573538692e-1;
const A166: f64 = -4.69762141536116384314449447206e0;
const A167: f64 = 7.68342119606259904184240953878e0;
const A168: f64 = 4.06898981839711007970213554331e0;
const A169: f64 = 3.56727187455281109270669543021e-1;
const A1613: f64 = -1.39902416515901462129418009734e-3;
const A1614: f64 = 2.9475147891527723389556272149e0;
const A1615: f64 = -9.15095847217987001081870187138e0;

// Dense-output coefficients (rows 4..7 of contd8).
const D41: f64 = -0.84289382761090128651353491142e+01;
const D46: f64 = 0.56671495351937776962531783590e+00;
const D47: f64 = -0.30689499459498916912797304727e+01;
const D48: f64 = 0.23846676565120698287728149680e+01;
const D49: f64 = 0.21170345824450282767155149946e+01;
const D410: f64 = -0.87139158377797299206789907490e+00;
const D411: f64 = 0.22404374302607882758541771650e+01;
const D412: f64 = 0.63157877876946881815570249290e+00;
const D413: f64 = -0.88990336451333310820698117400e-01;
const D414: f64 = 0.18148505520854727256656404962e+02;
const D415: f64 = -0.91946323924783554000451984436e+01;
const D416: f64 = -0.44360363875948939664310572000e+01;
const D51: f64 = 0.10427508642579134603413151009e+02;
const D56: f64 = 0.24228349177525818288430175319e+03;
const D57: f64 = 0.16520045171727028198505394887e+03;
const D58: f64 = -0.37454675472269020279518312152e+03;
const D59: f64 = -0.22113666853125306036270938578e+02;
const D510: f64 = 0.77334326684722638389603898808e+01;
const D511: f64 = -0.30674084731089398182061213626e+02;
const D512: f64 = -0.93321305264302278729567221706e+01;
const D513: f64 = 0.15697238121770843886131091075e+02;
const D514: f64 = -0.31139403219565177677282850411e+02;
const D515: f64 = -0.93529243588444783865713862664e+01;
const D516: f64 = 0.35816841486394083752465898540e+02;
const D61: f64 = 0.19985053242002433820987653617e+02;
const D66: f64 = -0.38703730874935176555105901742e+03;
const D67: f64 = -0.18917813819516756882830838328e+03;
const D68: f64 = 0.52780815920542364900561016686e+03;
const D69: f64 = -0.11573902539959630126141871134e+02;
const D610: f64 = 0.68812326946963000169666922661e+01;
const D611: f64 = -0.10006050966910838403183860980e+01;
const D612: f64 = 0.77771377980534432092869265740e+00;
const D613: f64 = -0.27782057523535084065932004339e+01;
const D614: f64 = -0.60196695231264120758267380846e+02;
const D615: f64 = 0.84320405506677161018159903784e+02;
const D616: f64 = 0.11992291136182789328035130030e+02;
const D71: f64 = -0.25693933462703749003312586129e+02;
const D76: f64 = -0.15418974869023643374053993627e+03;
const D77: f64 = -0.23152937917604549567536039109e+03;
const D78: f64 = 0.35763911791061412378285349910e+03;
const D79: f64 = 0.93405324183624310003907691704e+02;
const D710: f64 = -0.37458323136451633156875139351e+02;
const D711: f64 = 0.10409964950896230045147246184e+03;
const D712: f64 = 0.29840293426660503123344363579e+02;
const D713: f64 = -0.43533456590011143754432175058e+02;
const D714: f64 = 0.96324553959188282948394950600e+02;
const D715: f64 = -0.39177261675615439165231486172e+02;
const D716: f64 = -0.14972683625798562581422125276e+03;

/// Hairer's step-control constants (safety factor, step-ratio bounds; beta = 0, exponent 1/8).
const SAFE: f64 = 0.9;
const FAC1: f64 = 0.333;
const FAC2: f64 = 6.0;
const UROUND: f64 = 2.3e-16;

/// The smallest rtol DOP853 accepts (Hairer's `10 uround`).
pub const MIN_RTOL: f64 = 10.0 * UROUND;

/// `y + h * sum(a_j k_j)` componentwise.
macro_rules! comb {
    ($y:expr, $h:expr; $a0:expr => $k0:expr $(, $a:expr => $k:expr)*) => {{
        // (k a + ...) h: the f64 products commute, so these are the bits of h (a k + ...)
        let mut o = $y;
        for i in 0..4 {
            o[i] = $y[i] + ($k0[i] * $a0 $(+ $k[i] * $a)*) * $h;
        }
        o
    }};
}

/// Solver settings. The error per step is measured in the RMS norm of
/// `err_i / (atol + rtol max(|y_i|, |y_new_i|))` and kept below 1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    pub rtol: f64,
    pub atol: f64,
    /// First step; `None`: Hairer's initial-step guess.
    pub h0: Option<f64>,
    /// Largest step allowed.
    pub h_max: f64,
    /// Largest number of step attempts (accepted + rejected).
    pub max_steps: u64,
    /// Keep the dense output of every accepted step (3 extra force evaluations per step).
    pub dense: bool,
}

impl Options {
    pub fn new(rtol: f64, atol: f64) -> Self {
        Options {
            rtol,
            atol,
            h0: None,
            h_max: f64::INFINITY,
            max_steps: 50_000_000,
            dense: false,
        }
    }
    pub fn dense(mut self, on: bool) -> Self {
        self.dense = on;
        self
    }
    pub fn h_max(mut self, h: f64) -> Self {
        self.h_max = h;
        self
    }
    pub fn max_steps(mut self, n: u64) -> Self {
        self.max_steps = n;
        self
    }
}

/// Dense output: the `contd8` coefficients of every accepted step. The solution is a
/// degree-7 polynomial on each step, continuous across steps.
#[derive(Clone, Debug)]
pub struct Dense<T: Real = f64> {
    /// Step boundaries `t_0 < t_1 < ... < t_n` (`n` steps).
    t: Vec<f64>,
    /// Coefficients `rcont1..rcont8` of step `i`.
    c: Vec<[[T; 4]; 8]>,
    /// The state at `t_n`.
    last: [T; 4],
}

impl<T: Real> Dense<T> {
    /// Step boundaries, start and end included.
    pub fn times(&self) -> &[f64] {
        &self.t
    }
    pub fn t0(&self) -> f64 {
        self.t[0]
    }
    pub fn t_end(&self) -> f64 {
        self.t[self.t.len() - 1]
    }
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.c.len()
    }
    pub fn is_empty(&self) -> bool {
        self.c.is_empty()
    }
    /// State at the start of step `i` (exact step value, no interpolation).
    pub fn node(&self, i: usize) -> [T; 4] {
        if i < self.c.len() {
            self.c[i][0]
        } else {
            self.last
        }
    }

    /// Index of the step containing `t` and `t` itself clamped into the range; an error
    /// outside `[t0, t_end]` beyond a relative round-off slack of 1e-13.
    pub fn locate(&self, t: f64) -> Result<(usize, f64)> {
        let (t0, t1) = (self.t0(), self.t_end());
        let slack = 1e-13 * t0.abs().max(t1.abs()).max(1e-300);
        if !t.is_finite() || t < t0 - slack || t > t1 + slack || self.c.is_empty() {
            return Err(Error::Msg(format!(
                "dense output asked for t = {t} outside its range [{t0}, {t1}] (never extrapolated)"
            )));
        }
        let t = t.clamp(t0, t1);
        // First boundary strictly greater than t, minus one.
        let j = self.t.partition_point(|&b| b <= t);
        let i = j.saturating_sub(1).min(self.c.len() - 1);
        Ok((i, t))
    }

    /// Evaluate step `i`'s polynomial at `t` (Hairer's `contd8`).
    #[inline]
    pub fn eval_in(&self, i: usize, t: f64) -> [T; 4] {
        let h = self.t[i + 1] - self.t[i];
        let s = (t - self.t[i]) / h;
        let s1 = 1.0 - s;
        let r = &self.c[i];
        let mut o = r[0];
        for k in 0..4 {
            let conpar = r[4][k] + (r[5][k] + (r[6][k] + r[7][k] * s) * s1) * s;
            o[k] = r[0][k] + (r[1][k] + (r[2][k] + (r[3][k] + conpar * s1) * s) * s1) * s;
        }
        o
    }

    /// The solution at any `t` in `[t0, t_end]`; an error outside (never extrapolated).
    pub fn eval(&self, t: f64) -> Result<[T; 4]> {
        let (i, t) = self.locate(t)?;
        Ok(self.eval_in(i, t))
    }
}

/// The result of a solve.
#[derive(Clone, Debug)]
pub struct Solution<T: Real = f64> {
    pub t0: f64,
    /// Final time (= the requested `t_end`).
    pub t: f64,
    /// Final state.
    pub z: [T; 4],
    /// Right-hand-side evaluations.
    pub nfev: u64,
    /// Accepted steps.
    pub steps: u64,
    /// Rejected step attempts.
    pub rejected: u64,
    /// Dense output when requested.
    pub dense: Option<Dense<T>>,
}

/// Hairer's initial step guess for a method of order `iord`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn initial_step<T: Real, F: FnMut(f64, &[T; 4]) -> [T; 4]>(
    f: &mut F,
    t0: f64,
    y0: &[T; 4],
    f0: &[T; 4],
    iord: i32,
    rtol: f64,
    atol: f64,
    h_max: f64,
    nfev: &mut u64,
) -> f64 {
    let (y0v, f0v) = (vals(y0), vals(f0));
    let mut dnf = 0.0;
    let mut dny = 0.0;
    for i in 0..4 {
        let sk = atol + rtol * y0v[i].abs();
        dnf += (f0v[i] / sk).powi(2);
        dny += (y0v[i] / sk).powi(2);
    }
    let mut h = if dnf <= 1e-10 || dny <= 1e-10 {
        1e-6
    } else {
        (dny / dnf).sqrt() * 0.01
    };
    h = h.min(h_max);
    let y1 = comb!(*y0, h; 1.0 => f0);
    let f1 = vals(&f(t0 + h, &y1));
    *nfev += 1;
    let mut der2 = 0.0;
    for i in 0..4 {
        let sk = atol + rtol * y0v[i].abs();
        der2 += ((f1[i] - f0v[i]) / sk).powi(2);
    }
    let der2 = der2.sqrt() / h;
    let der12 = der2.abs().max(dnf.sqrt());
    let h1 = if der12 <= 1e-15 {
        (h * 1e-3).max(1e-6)
    } else {
        (0.01 / der12).powf(1.0 / iord as f64)
    };
    let h = (100.0 * h).min(h1).min(h_max);
    if h.is_finite() && h > 0.0 {
        h
    } else {
        1e-6
    }
}

/// Integrate `z' = f(t, z)` from `(t0, z0)` to `t_end >= t0` with DOP853.
///
/// `check(t, z)` runs on every accepted step end; an error from it stops the solve and is
/// returned as is (use it for plunge / escape detection). Non-finite states are errors.
///
/// Generic over the scalar: with dual numbers (`T = Lanes<N>`) the step-size control reads
/// the real parts only, so the solve takes the f64 solve's own accepted step sequence (the
/// real parts are its bits) and the lanes carry the exact derivative of that discrete map,
/// dense output included: forward-mode AD through the integrator, with the step sizes held
/// as the primal chose them (their own derivative is the controller's, not the solution's).
pub fn solve<T, F, C>(
    mut f: F,
    t0: f64,
    z0: &[T; 4],
    t_end: f64,
    opt: &Options,
    mut check: C,
) -> Result<Solution<T>>
where
    T: Real,
    F: FnMut(f64, &[T; 4]) -> [T; 4],
    C: FnMut(f64, &[T; 4]) -> Result<()>,
{
    if !(opt.rtol.is_finite() && opt.rtol > MIN_RTOL && opt.rtol < 1.0) {
        return Err(Error::domain(
            "rtol",
            opt.rtol,
            "DOP853 needs 10 * 2.3e-16 < rtol < 1",
        ));
    }
    if !(opt.atol.is_finite() && opt.atol >= 0.0) {
        return Err(Error::domain("atol", opt.atol, "must be finite and >= 0"));
    }
    if !(t0.is_finite() && t_end.is_finite() && t_end >= t0) {
        return Err(Error::Msg(format!(
            "DOP853 integrates forward only: t0 = {t0}, t_end = {t_end}"
        )));
    }
    if z0.iter().any(|v| !val(*v).is_finite()) {
        return Err(Error::NonFinite {
            t: Some(t0),
            what: format!("initial state {:?}", vals(z0)),
        });
    }
    let (rtol, atol) = (opt.rtol, opt.atol);
    let h_max = if opt.h_max.is_finite() && opt.h_max > 0.0 {
        opt.h_max.min(t_end - t0)
    } else {
        t_end - t0
    };
    let mut dense = if opt.dense {
        let cap = 1024;
        let mut d = Dense {
            t: Vec::with_capacity(cap),
            c: Vec::with_capacity(cap),
            last: *z0,
        };
        d.t.push(t0);
        Some(d)
    } else {
        None
    };
    let mut sol = Solution {
        t0,
        t: t0,
        z: *z0,
        nfev: 0,
        steps: 0,
        rejected: 0,
        dense: None,
    };
    if t_end == t0 {
        sol.dense = dense;
        return Ok(sol);
    }

    let mut x = t0;
    let mut y = *z0;
    let mut k1 = f(x, &y);
    let mut nfev = 1u64;
    let mut h = match opt.h0 {
        Some(h) if h.is_finite() && h > 0.0 => h.min(h_max),
        _ => initial_step(&mut f, x, &y, &k1, 8, rtol, atol, h_max, &mut nfev),
    };
    let expo1 = 1.0 / 8.0;
    let facc1 = 1.0 / FAC1;
    let facc2 = 1.0 / FAC2;
    let mut reject = false;
    let mut attempts = 0u64;

    loop {
        attempts += 1;
        if attempts > opt.max_steps {
            return Err(Error::Msg(format!(
                "DOP853: more than {} steps needed (stopped at t = {x:.6})",
                opt.max_steps
            )));
        }
        if 0.1 * h.abs() <= x.abs() * UROUND || h <= 0.0 || !h.is_finite() {
            return Err(Error::Stall { h, t: x });
        }
        let mut last = false;
        if x + 1.01 * h - t_end > 0.0 {
            h = t_end - x;
            last = true;
        }
        let k2 = f(x + C2 * h, &comb!(y, h; A21 => k1));
        let k3 = f(x + C3 * h, &comb!(y, h; A31 => k1, A32 => k2));
        let k4 = f(x + C4 * h, &comb!(y, h; A41 => k1, A43 => k3));
        let k5 = f(x + C5 * h, &comb!(y, h; A51 => k1, A53 => k3, A54 => k4));
        let k6 = f(x + C6 * h, &comb!(y, h; A61 => k1, A64 => k4, A65 => k5));
        let k7 = f(
            x + C7 * h,
            &comb!(y, h; A71 => k1, A74 => k4, A75 => k5, A76 => k6),
        );
        let k8 = f(
            x + C8 * h,
            &comb!(y, h; A81 => k1, A84 => k4, A85 => k5, A86 => k6, A87 => k7),
        );
        let k9 = f(
            x + C9 * h,
            &comb!(y, h; A91 => k1, A94 => k4, A95 => k5, A96 => k6, A97 => k7, A98 => k8),
        );
        let k10 = f(
            x + C10 * h,
            &comb!(y, h; A101 => k1, A104 => k4, A105 => k5, A106 => k6, A107 => k7, A108 => k8, A109 => k9),
        );
        let k11 = f(
            x + C11 * h,
            &comb!(y, h; A111 => k1, A114 => k4, A115 => k5, A116 => k6, A117 => k7, A118 => k8, A119 => k9, A1110 => k10),
        );
        let xph = x + h;
        let k12 = f(
            xph,
            &comb!(y, h; A121 => k1, A124 => k4, A125 => k5, A126 => k6, A127 => k7, A128 => k8, A129 => k9, A1210 => k10, A1211 => k11),
        );
        nfev += 11;
        let mut ynew = y;
        let mut err = 0.0;
        let mut err2 = 0.0;
        for i in 0..4 {
            let bsum = k1[i] * B1
                + k6[i] * B6
                + k7[i] * B7
                + k8[i] * B8
                + k9[i] * B9
                + k10[i] * B10
                + k11[i] * B11
                + k12[i] * B12;
            ynew[i] = y[i] + bsum * h;
            // the error estimate and the step control on the real parts alone
            let (b, k1v, k9v, k12v) = (val(bsum), val(k1[i]), val(k9[i]), val(k12[i]));
            let sk = atol + rtol * val(y[i]).abs().max(val(ynew[i]).abs());
            let e3 = b - BHH1 * k1v - BHH2 * k9v - BHH3 * k12v;
            err2 += (e3 / sk).powi(2);
            let e5 = ER1 * k1v
                + ER6 * val(k6[i])
                + ER7 * val(k7[i])
                + ER8 * val(k8[i])
                + ER9 * k9v
                + ER10 * val(k10[i])
                + ER11 * val(k11[i])
                + ER12 * k12v;
            err += (e5 / sk).powi(2);
        }
        let mut deno = err + 0.01 * err2;
        if deno <= 0.0 {
            deno = 1.0;
        }
        let err = h.abs() * err * (1.0 / (4.0 * deno)).sqrt();
        if !err.is_finite() {
            // Non-finite stage values: shrink hard and retry.
            sol.rejected += 1;
            h *= 0.1;
            reject = true;
            continue;
        }
        let fac11 = err.powf(expo1);
        let fac = (fac11 / SAFE).clamp(facc2, facc1);
        let mut hnew = h / fac;
        if err <= 1.0 {
            let k13 = f(xph, &ynew);
            nfev += 1;
            if let Some(d) = dense.as_mut() {
                let mut r = [[T::zero(); 4]; 8];
                for i in 0..4 {
                    r[0][i] = y[i];
                    let ydiff = ynew[i] - y[i];
                    r[1][i] = ydiff;
                    let bspl = k1[i] * h - ydiff;
                    r[2][i] = bspl;
                    r[3][i] = ydiff - k13[i] * h - bspl;
                    r[4][i] = k1[i] * D41
                        + k6[i] * D46
                        + k7[i] * D47
                        + k8[i] * D48
                        + k9[i] * D49
                        + k10[i] * D410
                        + k11[i] * D411
                        + k12[i] * D412;
                    r[5][i] = k1[i] * D51
                        + k6[i] * D56
                        + k7[i] * D57
                        + k8[i] * D58
                        + k9[i] * D59
                        + k10[i] * D510
                        + k11[i] * D511
                        + k12[i] * D512;
                    r[6][i] = k1[i] * D61
                        + k6[i] * D66
                        + k7[i] * D67
                        + k8[i] * D68
                        + k9[i] * D69
                        + k10[i] * D610
                        + k11[i] * D611
                        + k12[i] * D612;
                    r[7][i] = k1[i] * D71
                        + k6[i] * D76
                        + k7[i] * D77
                        + k8[i] * D78
                        + k9[i] * D79
                        + k10[i] * D710
                        + k11[i] * D711
                        + k12[i] * D712;
                }
                let k14 = f(
                    x + C14 * h,
                    &comb!(y, h; A141 => k1, A147 => k7, A148 => k8, A149 => k9, A1410 => k10, A1411 => k11, A1412 => k12, A1413 => k13),
                );
                let k15 = f(
                    x + C15 * h,
                    &comb!(y, h; A151 => k1, A156 => k6, A157 => k7, A158 => k8, A1511 => k11, A1512 => k12, A1513 => k13, A1514 => k14),
                );
                let k16 = f(
                    x + C16 * h,
                    &comb!(y, h; A161 => k1, A166 => k6, A167 => k7, A168 => k8, A169 => k9, A1613 => k13, A1614 => k14, A1615 => k15),
                );
                nfev += 3;
                for i in 0..4 {
                    r[4][i] =
                        (r[4][i] + k13[i] * D413 + k14[i] * D414 + k15[i] * D415 + k16[i] * D416)
                            * h;
                    r[5][i] =
                        (r[5][i] + k13[i] * D513 + k14[i] * D514 + k15[i] * D515 + k16[i] * D516)
                            * h;
                    r[6][i] =
                        (r[6][i] + k13[i] * D613 + k14[i] * D614 + k15[i] * D615 + k16[i] * D616)
                            * h;
                    r[7][i] =
                        (r[7][i] + k13[i] * D713 + k14[i] * D714 + k15[i] * D715 + k16[i] * D716)
                            * h;
                }
                d.c.push(r);
                d.t.push(if last { t_end } else { xph });
                d.last = ynew;
            }
            let xn = if last { t_end } else { xph };
            if ynew.iter().any(|v| !val(*v).is_finite()) {
                return Err(Error::NonFinite {
                    t: Some(xn),
                    what: format!("DOP853 state {:?}", vals(&ynew)),
                });
            }
            sol.steps += 1;
            check(xn, &ynew)?;
            y = ynew;
            x = xn;
            k1 = k13;
            if last {
                break;
            }
            if hnew > h_max {
                hnew = h_max;
            }
            if reject {
                hnew = hnew.min(h);
            }
            reject = false;
        } else {
            hnew = h / facc1.min(fac11 / SAFE);
            reject = true;
            sol.rejected += 1;
        }
        h = hnew;
    }
    sol.t = x;
    sol.z = y;
    sol.nfev = nfev;
    sol.dense = dense;
    Ok(sol)
}
