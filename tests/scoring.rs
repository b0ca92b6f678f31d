//! The five diagnostic failure modes of SPEC 2, each shown impossible by construction, on
//! synthetic references with exact answers (Kepler circles, an analytic inspiral).

use sinfonia::bench::scoring::{dphi_series, score, unwrap_diff, Reference, Score};
use sinfonia::error::{Error, Result};
use sinfonia::physics::kepler::flow_f64;
use sinfonia::physics::system::{wrap, State, System};
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Exact Kepler orbit from `z0` (dense by construction); counts requests outside its range.
struct KeplerRef {
    z0: State,
    t_max: f64,
    outside: AtomicUsize,
}

impl KeplerRef {
    fn new(z0: State, t_max: f64) -> Self {
        Self {
            z0,
            t_max,
            outside: AtomicUsize::new(0),
        }
    }
}

impl Reference for KeplerRef {
    fn state_at(&self, t: f64) -> Result<State> {
        if !(0.0..=self.t_max).contains(&t) {
            self.outside.fetch_add(1, Ordering::SeqCst);
            return Err(Error::msg(format!("t = {t} outside [0, {}]", self.t_max)));
        }
        flow_f64(&self.z0, t)
    }
    fn t_max(&self) -> f64 {
        self.t_max
    }
}

/// A truth stored on its own sample grid (unrelated to any arm's), made dense exactly by the
/// Kepler flow from the sample at or before `t`.
struct SampledKepler {
    ts: Vec<f64>,
    zs: Vec<State>,
}

impl SampledKepler {
    fn new(z0: State, dt: f64, t_max: f64) -> Self {
        let n = (t_max / dt).floor() as usize;
        let ts: Vec<f64> = (0..=n).map(|i| i as f64 * dt).collect();
        let zs = ts.iter().map(|&t| flow_f64(&z0, t).unwrap()).collect();
        Self { ts, zs }
    }
    fn nearest(&self, t: f64) -> State {
        let i = self.ts.partition_point(|&x| x < t).min(self.ts.len() - 1);
        let j = if i > 0 && (t - self.ts[i - 1]) < (self.ts[i] - t) {
            i - 1
        } else {
            i
        };
        self.zs[j]
    }
}

impl Reference for SampledKepler {
    fn state_at(&self, t: f64) -> Result<State> {
        if !(0.0..=self.t_max()).contains(&t) {
            return Err(Error::msg("outside"));
        }
        let i = self.ts.partition_point(|&x| x <= t) - 1;
        flow_f64(&self.zs[i], t - self.ts[i])
    }
    fn t_max(&self) -> f64 {
        *self.ts.last().unwrap()
    }
}

/// Analytic quasi-circular inspiral: `r = (1 - t/tc)^(1/4)`, `omega = r^(-3/2)`.
struct Inspiral {
    tc: f64,
}

impl Reference for Inspiral {
    fn state_at(&self, t: f64) -> Result<State> {
        if !(0.0..=self.t_max()).contains(&t) {
            return Err(Error::msg("outside"));
        }
        let u = 1.0 - t / self.tc;
        let r = u.powf(0.25);
        let phi = 1.6 * self.tc * (1.0 - u.powf(0.625));
        let w = u.powf(-0.375);
        let rdot = -0.25 / self.tc * u.powf(-0.75);
        let (s, c) = phi.sin_cos();
        Ok([r * c, r * s, rdot * c - r * w * s, rdot * s + r * w * c])
    }
    fn t_max(&self) -> f64 {
        0.95 * self.tc
    }
}

fn rotate(z: &State, a: f64) -> State {
    let (s, c) = a.sin_cos();
    [
        c * z[0] - s * z[1],
        s * z[0] + c * z[1],
        c * z[2] - s * z[3],
        s * z[2] + c * z[3],
    ]
}

fn circle(r: f64) -> State {
    [r, 0.0, 0.0, r.powf(-0.5)]
}

fn grid(h: f64, t_end: f64) -> Vec<f64> {
    let n = (t_end / h).floor() as usize;
    (0..=n).map(|i| i as f64 * h).collect()
}

fn sys() -> System {
    System::paper()
}

// (a) Unwrap aliasing: windows of exactly half an orbit.
#[test]
fn half_orbit_windows_do_not_alias() {
    let sys = sys();
    let truth = KeplerRef::new(circle(1.0), sys.t_coal);
    // Arm: a slightly tighter circle, so it advances a little MORE than pi per window.
    let ra: f64 = 0.9996;
    let wa = ra.powf(-1.5);
    let t = grid(PI, 0.9 * sys.t_coal + 10.0);
    let z: Vec<State> = t
        .iter()
        .map(|&tn| flow_f64(&circle(ra), tn).unwrap())
        .collect();
    let exact = |tn: f64| (wa - 1.0) * tn;

    let d = dphi_series(&t, &z, &truth).unwrap();
    assert_eq!(d.len(), t.len());
    for (n, &tn) in t.iter().enumerate() {
        assert!(
            (d[n] - exact(tn)).abs() < 1e-8,
            "n = {n}: {} vs {}",
            d[n],
            exact(tn)
        );
    }
    let s = score(&sys, &t, &z, &truth, 0.9).unwrap();
    assert!(s.t_final <= 0.9 * sys.t_coal && s.t_final + PI > 0.9 * sys.t_coal);
    assert!((s.dphi_rad - exact(s.t_final)).abs() < 1e-8);
    assert!(
        s.dphi_rad > 4.0,
        "the difference itself wraps past pi and is continued: {}",
        s.dphi_rad
    );
    assert_eq!(s.trk, 1.0);
    eprintln!("{s}; naive would alias");
    assert!((s.exponent.unwrap() - 1.0).abs() < 1e-6, "{:?}", s.exponent);

    // What unwrapping the arm's own phases on its grid would have given: aliased.
    let mut naive = 0.0;
    for zn in &z[1..] {
        naive = unwrap_diff(naive, zn[1].atan2(zn[0]));
    }
    let naive_dphi = naive - *t.last().unwrap(); // truth phase = t exactly (omega = 1)
    assert!(
        (naive_dphi - exact(*t.last().unwrap())).abs() > 100.0,
        "naive {naive_dphi}"
    );

    // Irregular windows around half an orbit (0.8 pi .. 1.2 pi) are equally exact.
    let mut t2 = vec![0.0];
    while *t2.last().unwrap() < 3000.0 {
        let n = t2.len() as f64;
        t2.push(t2.last().unwrap() + PI * (1.0 + 0.2 * n.sin()));
    }
    let z2: Vec<State> = t2
        .iter()
        .map(|&tn| flow_f64(&circle(ra), tn).unwrap())
        .collect();
    let d2 = dphi_series(&t2, &z2, &truth).unwrap();
    for (n, &tn) in t2.iter().enumerate() {
        assert!((d2[n] - exact(tn)).abs() < 1e-8);
    }
}

// (b) Nearest-neighbour time matching: the truth's samples are not at the arm's times.
#[test]
fn truth_is_dense_not_nearest_neighbour() {
    let sys = sys();
    let z0 = circle(1.0);
    let truth = SampledKepler::new(z0, 0.37, sys.t_coal);
    let delta = |t: f64| 1e-9 * t * t;
    let t = grid(0.5, 0.9 * sys.t_coal);
    let z: Vec<State> = t
        .iter()
        .map(|&tn| rotate(&flow_f64(&z0, tn).unwrap(), delta(tn)))
        .collect();

    let s = score(&sys, &t, &z, &truth, 0.9).unwrap();
    assert!(
        (s.dphi_rad - delta(s.t_final)).abs() < 1e-10,
        "{} vs {}",
        s.dphi_rad,
        delta(s.t_final)
    );
    assert!((s.exponent.unwrap() - 2.0).abs() < 1e-6, "{:?}", s.exponent);
    let d = dphi_series(&t, &z, &truth).unwrap();
    let worst = t
        .iter()
        .zip(&d)
        .map(|(&tn, &dn)| (dn - delta(tn)).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-10, "{worst:e}");

    // Matching to the nearest truth sample instead would be off by up to omega * dt / 2.
    let nn_worst = t
        .iter()
        .zip(&z)
        .map(|(&tn, zn)| {
            let zt = truth.nearest(tn);
            (wrap(zn[1].atan2(zn[0]) - zt[1].atan2(zt[0])) - delta(tn)).abs()
        })
        .fold(0.0, f64::max);
    assert!(nn_worst > 0.1, "{nn_worst}");
}

// (c) Flat extrapolation: an arm grid that runs past the reference's range.
#[test]
fn never_past_the_reference_range() {
    let sys = sys();
    let t_max = 0.5 * sys.t_coal;
    let truth = KeplerRef::new(circle(1.0), t_max);
    let delta = |t: f64| 1e-4 * t;
    let t = grid(1.0, 0.9 * sys.t_coal + 5.0);
    let z: Vec<State> = t
        .iter()
        .map(|&tn| rotate(&flow_f64(&circle(1.0), tn).unwrap(), delta(tn)))
        .collect();

    let d = dphi_series(&t, &z, &truth).unwrap();
    assert_eq!(
        d.len(),
        t.partition_point(|&x| x <= t_max),
        "a prefix, never extrapolated"
    );
    let s = score(&sys, &t, &z, &truth, 0.9).unwrap();
    assert_eq!(
        truth.outside.load(Ordering::SeqCst),
        0,
        "the truth was never asked past t_max"
    );
    assert!(s.t_final <= t_max && s.t_final > t_max - 1.0);
    assert!(
        (s.dphi_rad - delta(s.t_final)).abs() < 1e-9,
        "exact at t_final, not a held value"
    );
    assert!(!s.complete && s.lost && s.t_lost.is_none());
    assert!((s.trk - s.t_final / (0.9 * sys.t_coal)).abs() < 1e-12);
    assert_eq!(s.phase_result(), None);
    let line = s.summary();
    eprintln!("{line}");
    assert!(
        line.contains("INCOMPLETE") && line.contains("NOT A RESULT"),
        "{line}"
    );

    // A reference that cannot even cover the first window is an error, not a flat value.
    let tiny = KeplerRef::new(circle(1.0), 0.5);
    assert!(score(&sys, &t, &z, &tiny, 0.9).is_err());
    assert_eq!(tiny.outside.load(Ordering::SeqCst), 0);
}

// The phase figure is read at the last endpoint at or before frac * t_coal.
#[test]
fn last_endpoint_at_or_before_frac() {
    let sys = sys();
    let truth = KeplerRef::new(circle(1.0), sys.t_coal);
    let h = 0.7;
    let delta = |t: f64| 1e-5 * t;
    let t = grid(h, 0.95 * sys.t_coal);
    let z: Vec<State> = t
        .iter()
        .map(|&tn| rotate(&flow_f64(&circle(1.0), tn).unwrap(), delta(tn)))
        .collect();
    let s = score(&sys, &t, &z, &truth, 0.9).unwrap();
    let span = 0.9 * sys.t_coal;
    let want = t.iter().rposition(|&x| x <= span).unwrap();
    assert_eq!(s.windows, want);
    assert_eq!(s.t_final, t[want]);
    assert!(t[want] <= span && t[want + 1] > span);
    assert!((s.dphi_rad - delta(t[want])).abs() < 1e-10);
    assert!(s.complete && !s.lost && s.trk == 1.0);

    // A grid that stops within one window short of the span is complete.
    let s2 = score(&sys, &t[..want + 1], &z[..want + 1], &truth, 0.9).unwrap();
    assert!(s2.complete && s2.trk == 1.0 && s2.windows == want);
    // One that stops far short is not.
    let s3 = score(&sys, &t[..want / 2], &z[..want / 2], &truth, 0.9).unwrap();
    assert!(!s3.complete && s3.lost && s3.trk < 0.51);
}

// (d) Decimated scoring: a one-window glitch in the middle is seen.
#[test]
fn every_endpoint_is_scored() {
    let sys = sys();
    let truth = KeplerRef::new(circle(1.0), sys.t_coal);
    let t = grid(1.0, 0.9 * sys.t_coal);
    let mut z: Vec<State> = t
        .iter()
        .map(|&tn| flow_f64(&circle(1.0), tn).unwrap())
        .collect();
    let (g_phase, g_radius) = (2003, 3001);
    z[g_phase] = rotate(&z[g_phase], 0.5);
    for c in z[g_radius].iter_mut() {
        *c *= 1.15; // radius 15% off at one endpoint only
    }

    let d = dphi_series(&t, &z, &truth).unwrap();
    for (n, &dn) in d.iter().enumerate() {
        let want = if n == g_phase { 0.5 } else { 0.0 };
        assert!((dn - want).abs() < 1e-9, "n = {n}: {dn}");
    }
    let s = score(&sys, &t, &z, &truth, 0.9).unwrap();
    assert_eq!(s.t_lost, Some(t[g_radius]));
    assert!((s.trk - t[g_radius - 1] / (0.9 * sys.t_coal)).abs() < 1e-12);
    assert!(s.lost && s.phase_result().is_none());
    assert!(
        (s.max_step_rad - 0.5).abs() < 1e-9,
        "the phase glitch shows in the step record"
    );

    // The same arm taken every 10th endpoint misses both glitches: that is why the scorer
    // takes the arm's full grid and uses every point of it.
    let td: Vec<f64> = t.iter().step_by(10).copied().collect();
    let zd: Vec<State> = z.iter().step_by(10).copied().collect();
    let sd = score(&sys, &td, &zd, &truth, 0.9).unwrap();
    assert_eq!(sd.trk, 1.0);
    assert!(sd.max_step_rad < 1e-9);
}

// (e) Phase after tracking is lost is not a result.
#[test]
fn lost_track_is_flagged() {
    let sys = sys();
    let truth = Inspiral { tc: sys.t_coal };
    let t = grid(1.0, 0.9 * sys.t_coal);
    // An arm that does not inspiral at all.
    let z: Vec<State> = t
        .iter()
        .map(|&tn| flow_f64(&circle(1.0), tn).unwrap())
        .collect();
    let s = score(&sys, &t, &z, &truth, 0.9).unwrap();
    let t_loss = sys.t_coal * (1.0 - 1.1f64.powi(-4)); // (1 - t/tc)^(-1/4) = 1.1
    let tl = s.t_lost.unwrap();
    assert!(tl >= t_loss && tl < t_loss + 1.0, "{tl} vs {t_loss}");
    assert!((s.trk - (tl - 1.0) / (0.9 * sys.t_coal)).abs() < 1e-12);
    assert!(s.lost && s.trk < 0.36 && s.trk > 0.35);
    assert_eq!(s.phase_result(), None);
    let line = s.summary();
    eprintln!("{line}");
    let (i_trk, i_phase) = (line.find("trk@10%").unwrap(), line.find("dphi").unwrap());
    assert!(i_trk < i_phase, "trk is printed before the phase: {line}");
    assert!(
        line.contains("LOST") && line.contains("NOT A RESULT"),
        "{line}"
    );
    assert_eq!(format!("{s}"), line);
    // The exponent uses tracked endpoints only.
    assert!(s.exponent_points > 0 && s.exponent_points <= (tl - 0.02 * sys.t_coal) as usize + 1);

    // The truth against itself: tracked, a result, no flag.
    let zt: Vec<State> = t.iter().map(|&tn| truth.state_at(tn).unwrap()).collect();
    let st = score(&sys, &t, &zt, &truth, 0.9).unwrap();
    assert!(!st.lost && st.trk == 1.0 && st.dphi_rad == 0.0 && st.exponent.is_none());
    assert_eq!(st.phase_result(), Some(0.0));
    eprintln!("{st}");
    assert!(!st.summary().contains("NOT A RESULT"), "{}", st.summary());
    let json = serde_json::to_string(&st).unwrap();
    assert!(json.contains("\"trk\":1.0"));
}

#[test]
fn bad_grids_are_errors() {
    let sys = sys();
    let truth = KeplerRef::new(circle(1.0), sys.t_coal);
    let t = grid(1.0, 100.0);
    let z: Vec<State> = t
        .iter()
        .map(|&tn| flow_f64(&circle(1.0), tn).unwrap())
        .collect();
    assert!(
        score(&sys, &t[..50], &z, &truth, 0.9).is_err(),
        "length mismatch"
    );
    assert!(
        score(&sys, &t[1..], &z[1..], &truth, 0.9).is_err(),
        "must start at t = 0"
    );
    let mut tb = t.clone();
    tb[10] = tb[9];
    assert!(score(&sys, &tb, &z, &truth, 0.9).is_err(), "not increasing");
    assert!(score(&sys, &t, &z, &truth, 0.0).is_err());
    assert!(score(&sys, &t, &z, &truth, 1.5).is_err());
    assert!(score(&sys, &t[..1], &z[..1], &truth, 0.9).is_err());
    // A non-finite arm state is a lost track, not a panic.
    let mut zn = z.clone();
    zn[20] = [f64::NAN; 4];
    let s: Score = score(&sys, &t, &zn, &truth, 0.9).unwrap();
    assert_eq!(s.t_lost, Some(t[20]));
}

// The continued difference is only unambiguous while it moves less than pi per window; a
// score where it moved more than pi/2 in one window says so.
#[test]
fn fast_moving_difference_is_warned() {
    let sys = sys();
    let truth = KeplerRef::new(circle(1.0), sys.t_coal);
    let t = grid(1.0, 100.0);
    let z: Vec<State> = t
        .iter()
        .map(|&tn| rotate(&flow_f64(&circle(1.0), tn).unwrap(), 2.0 * tn))
        .collect();
    let s = score(&sys, &t, &z, &truth, 0.01).unwrap();
    assert!(s.max_step_rad > 1.9, "{}", s.max_step_rad);
    assert!(s.summary().contains("WARNING"), "{}", s.summary());
}
