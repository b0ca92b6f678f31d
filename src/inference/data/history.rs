//! User phase histories: a CSV `t,phase` (optionally `t,phase,sigma`), validated, unwrapped
//! on its own grid and interpolated by a 4th-order local cubic Hermite (never extrapolated,
//! never nearest-neighbour).
//!
//! Format: optional `#` comment lines and blank lines, a header `t,phase` or
//! `t,phase,sigma` (case-insensitive), then one row per sample with as many fields as the
//! header; fields may carry surrounding whitespace. The phase may be wrapped or unwrapped.
//! The optional third column `sigma` is the per-sample 1-sigma phase noise, in the units of
//! the phase column (finite and > 0 on every row); it is kept row for row with `t` and
//! `phase` ([`PhaseHistory::sigma`]) and is not interpolated.

use crate::error::{Error, Result};
use crate::physics::system::wrap;
use std::f64::consts::PI;
use std::path::Path;

/// Fewest data rows accepted.
pub const MIN_ROWS: usize = 8;

/// Smallest time step of a history, relative to its span.
pub const MIN_REL_STEP: f64 = 1e-12;

/// A phase history: `t` strictly increasing, `phase` unwrapped (continuous), as made by
/// [`PhaseHistory::parse`] or [`PhaseHistory::new`].
#[derive(Clone, Debug)]
pub struct PhaseHistory {
    pub t: Vec<f64>,
    pub phase: Vec<f64>,
    /// Per-sample 1-sigma phase noise (same units as `phase`, one per row, each finite and
    /// > 0), from a `sigma` column or [`PhaseHistory::with_sigma`]; `None` when not given.
    pub sigma: Option<Vec<f64>>,
    pub source: String,
}

impl PhaseHistory {
    /// Read and validate a history from a CSV file.
    pub fn read(path: &Path) -> Result<PhaseHistory> {
        let source = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| Error::File {
            file: source.clone(),
            line: 0,
            why: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, &source)
    }

    /// Parse and validate CSV text; `source` names the file in errors.
    ///
    /// Columns `t,phase[,sigma]` with a header line; the phase may be wrapped into
    /// `(-pi, pi]` (it is unwrapped) or accumulated; at least 8 rows. A bad row is refused
    /// with the file and its line:
    ///
    /// ```
    /// use sinfonia::inference::data::history::PhaseHistory;
    ///
    /// let mut csv = String::from("t,phase\n");
    /// for i in 0..10 {
    ///     csv += &format!("{i},{}\n", 0.5 * i as f64);
    /// }
    /// let h = PhaseHistory::parse(&csv, "obs.csv")?;
    /// assert_eq!(h.t.len(), 10);
    /// assert!((h.phase_at(1.5).unwrap() - 0.75).abs() < 1e-12);
    ///
    /// let bad = PhaseHistory::parse(&csv.replace("\n4,2\n", "\n4,oops\n"), "obs.csv");
    /// let msg = bad.unwrap_err().to_string();
    /// assert!(msg.starts_with("obs.csv:6:") && msg.contains("oops"), "{msg}");
    /// # Ok::<(), sinfonia::error::Error>(())
    /// ```
    pub fn parse(text: &str, source: &str) -> Result<PhaseHistory> {
        let err = |line: usize, why: String| Error::File {
            file: source.to_string(),
            line,
            why,
        };
        let rows = Rows::read(text, &err)?;
        rows.check_steps(&err)?;
        let phase = unwrap_phase(&rows.raw, &rows.lines_of, &err)?;
        Ok(PhaseHistory {
            t: rows.t,
            phase,
            sigma: rows.sigma,
            source: source.to_string(),
        })
    }

    /// This history with the per-sample noise `sigma` (one per row, each finite and > 0;
    /// errors name row i as line i + 2, as [`Self::new`] does).
    pub fn with_sigma(self, sigma: Vec<f64>) -> Result<PhaseHistory> {
        if sigma.len() != self.t.len() {
            return Err(Error::File {
                file: self.source.clone(),
                line: 0,
                why: format!("{} sigmas for {} samples", sigma.len(), self.t.len()),
            });
        }
        if let Some(i) = sigma.iter().position(|&v| !(v.is_finite() && v > 0.0)) {
            return Err(Error::File {
                file: self.source.clone(),
                line: i + 2,
                why: format!(
                    "sigma value `{}` must be finite and > 0 (the 1-sigma phase noise of the row)",
                    sigma[i]
                ),
            });
        }
        Ok(PhaseHistory {
            sigma: Some(sigma),
            ..self
        })
    }

    /// The history in other units: times divided by `t_unit`, phase and sigma divided by
    /// `phase_unit` (seconds and GW phase to code units and orbital phase: `t_unit` = T_u in
    /// s, `phase_unit` = 2). The source is unchanged. Both units must be finite and > 0
    /// (panics otherwise: a negative unit would reverse or flip the history).
    pub fn rescaled(&self, t_unit: f64, phase_unit: f64) -> PhaseHistory {
        assert!(
            t_unit.is_finite() && t_unit > 0.0 && phase_unit.is_finite() && phase_unit > 0.0,
            "PhaseHistory::rescaled: units must be finite and > 0 (t_unit {t_unit}, phase_unit {phase_unit})"
        );
        PhaseHistory {
            t: self.t.iter().map(|&x| x / t_unit).collect(),
            phase: self.phase.iter().map(|&x| x / phase_unit).collect(),
            sigma: self
                .sigma
                .as_ref()
                .map(|s| s.iter().map(|&x| x / phase_unit).collect()),
            source: self.source.clone(),
        }
    }

    /// Validate in-memory samples exactly as [`Self::parse`] does (errors name the line of
    /// [`to_csv_string`]`(t, phase)`: row i on line i + 2).
    pub fn new(t: &[f64], phase: &[f64], source: &str) -> Result<PhaseHistory> {
        if t.len() != phase.len() {
            return Err(Error::File {
                file: source.to_string(),
                line: 0,
                why: format!("{} times but {} phases", t.len(), phase.len()),
            });
        }
        Self::parse(&to_csv_string(t, phase), source)
    }

    fn len(&self) -> usize {
        self.t.len().min(self.phase.len())
    }

    /// Unwrapped phase at `t` (cubic Hermite, 4th order); `None` outside `[t_first, t_last]`.
    pub fn phase_at(&self, t: f64) -> Option<f64> {
        self.segment(t).map(|k| self.hermite(k, t).0)
    }

    /// The interval `k` (nodes k, k + 1) that holds `t`; `None` outside `[t_first, t_last]`
    /// or for fewer than 2 nodes.
    fn segment(&self, t: f64) -> Option<usize> {
        let n = self.len();
        if n < 2 || !(t >= self.t[0] && t <= self.t[n - 1]) {
            return None;
        }
        Some(count_at_most(&self.t[..n], t).clamp(1, n - 1) - 1)
    }

    /// [`Self::phase_at`] for many times; linear-time for sorted `ts`.
    pub fn phase_at_many(&self, ts: &[f64]) -> Vec<Option<f64>> {
        let n = self.len();
        if n < 2 {
            return vec![None; ts.len()];
        }
        let (t0, t1) = (self.t[0], self.t[n - 1]);
        let mut k = 0;
        ts.iter()
            .map(|&t| {
                if !(t >= t0 && t <= t1) {
                    return None;
                }
                if t < self.t[k] {
                    k = (self.t[..n].partition_point(|&x| x <= t)).clamp(1, n - 1) - 1;
                }
                while k + 2 < n && self.t[k + 1] <= t {
                    k += 1;
                }
                Some(self.hermite(k, t).0)
            })
            .collect()
    }

    /// Unwrapped phase and its time derivative at `t` (the same Hermite cubic);
    /// `None` outside `[t_first, t_last]`.
    pub fn phase_and_rate_at(&self, t: f64) -> Option<(f64, f64)> {
        self.segment(t).map(|k| self.hermite(k, t))
    }

    /// The node slopes the Hermite cubics use (each from the 5 nearest nodes), all at once.
    pub fn node_slopes(&self) -> Vec<f64> {
        let n = self.len();
        let (ta, tb) = (&self.t[..n], &self.phase[..n]);
        (0..n).map(|i| node_slope(ta, tb, i)).collect()
    }

    /// [`Self::phase_and_rate_at`] with the node slopes precomputed by
    /// [`Self::node_slopes`] (the same bits; many queries, e.g. a model's every window).
    pub fn phase_and_rate_with(&self, slopes: &[f64], t: f64) -> Option<(f64, f64)> {
        self.segment(t)
            .map(|k| self.hermite_from(k, t, slopes[k], slopes[k + 1]))
    }

    /// The cubic Hermite of interval `k` at `t`: value and time derivative.
    fn hermite(&self, k: usize, t: f64) -> (f64, f64) {
        let n = self.len();
        let (ta, tb) = (&self.t[..n], &self.phase[..n]);
        self.hermite_from(k, t, node_slope(ta, tb, k), node_slope(ta, tb, k + 1))
    }

    /// The same from the interval's end slopes `ma`, `mb`.
    fn hermite_from(&self, k: usize, t: f64, ma: f64, mb: f64) -> (f64, f64) {
        let (xa, xb) = (self.t[k], self.t[k + 1]);
        let h = xb - xa;
        let s = (t - xa) / h;
        let (s2, s3) = (s * s, s * s * s);
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        let (pa, pb) = (self.phase[k], self.phase[k + 1]);
        let value = h00 * pa + h10 * h * ma + h01 * pb + h11 * h * mb;
        let rate = ((6.0 * s2 - 6.0 * s) * pa + (-6.0 * s2 + 6.0 * s) * pb) / h
            + (3.0 * s2 - 4.0 * s + 1.0) * ma
            + (3.0 * s2 - 2.0 * s) * mb;
        (value, rate)
    }
}

/// The rows of a history's CSV text, as read (times, raw phases, the sigma column) with
/// their line numbers.
struct Rows {
    t: Vec<f64>,
    raw: Vec<f64>,
    sigma: Option<Vec<f64>>,
    lines_of: Vec<usize>,
}

type LineError<'a> = &'a dyn Fn(usize, String) -> Error;

impl Rows {
    /// The header and the rows: fields, numbers, strictly increasing t, positive sigma, at
    /// least [`MIN_ROWS`] rows.
    fn read(text: &str, err: LineError<'_>) -> Result<Rows> {
        let mut header_seen = false;
        // with a `sigma` column: 3 fields per row
        let mut with_sigma = false;
        let mut t: Vec<f64> = Vec::new();
        let mut raw: Vec<f64> = Vec::new();
        let mut sig: Vec<f64> = Vec::new();
        let mut lines_of: Vec<usize> = Vec::new();
        let mut last_line = 0;
        for (i, line) in text.lines().enumerate() {
            let ln = i + 1;
            last_line = ln;
            let s = line.trim_start_matches('\u{feff}').trim();
            if s.is_empty() || s.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = s.split(',').map(|f| f.trim()).collect();
            if !header_seen {
                if (fields.len() == 2 || fields.len() == 3)
                    && fields[0].eq_ignore_ascii_case("t")
                    && fields[1].eq_ignore_ascii_case("phase")
                    && (fields.len() == 2 || fields[2].eq_ignore_ascii_case("sigma"))
                {
                    header_seen = true;
                    with_sigma = fields.len() == 3;
                    continue;
                }
                return Err(err(
                    ln,
                    format!("expected the header `t,phase`, found `{s}` (`t,phase,sigma` is also accepted)"),
                ));
            }
            let [tv, pv] = read_row(&fields, with_sigma, ln, err)?;
            if let Some(&tp) = t.last() {
                if tv <= tp {
                    return Err(err(
                        ln,
                        format!("t = {tv} does not increase strictly (previous row: t = {tp})"),
                    ));
                }
            }
            if with_sigma {
                sig.push(read_sigma(fields[2], ln, err)?);
            }
            t.push(tv);
            raw.push(pv);
            lines_of.push(ln);
        }
        if !header_seen {
            return Err(err(
                last_line.max(1),
                "missing header `t,phase` (no header found)".into(),
            ));
        }
        if t.len() < MIN_ROWS {
            return Err(err(
                last_line.max(1),
                format!("only {} data rows; at least {MIN_ROWS} are needed", t.len()),
            ));
        }
        Ok(Rows {
            t,
            raw,
            sigma: with_sigma.then_some(sig),
            lines_of,
        })
    }

    /// A time step far below the span (e.g. a subnormal t after t = 0) leaves the
    /// interpolant's slopes without digits (or infinite): refused, naming the row.
    fn check_steps(&self, err: LineError<'_>) -> Result<()> {
        let t = &self.t;
        let span = t[t.len() - 1] - t[0];
        for k in 1..t.len() {
            let dt = t[k] - t[k - 1];
            if !(dt >= MIN_REL_STEP * span) {
                return Err(err(
                    self.lines_of[k],
                    format!(
                        "t = {} is only {dt:e} after the previous row (t = {}): steps below {MIN_REL_STEP:e} of the span {span:e} cannot be interpolated",
                        t[k],
                        t[k - 1]
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// One data row's field count, t and phase, each checked.
fn read_row(fields: &[&str], with_sigma: bool, ln: usize, err: LineError<'_>) -> Result<[f64; 2]> {
    if with_sigma && fields.len() != 3 {
        return Err(err(
            ln,
            format!("expected 3 fields (t,phase,sigma), found {}", fields.len()),
        ));
    }
    if !with_sigma && fields.len() != 2 {
        return Err(err(
            ln,
            format!("expected 2 fields (t,phase), found {}", fields.len()),
        ));
    }
    let mut vals = [0.0; 2];
    for (k, name) in ["t", "phase"].iter().enumerate() {
        let v: f64 = fields[k]
            .parse()
            .map_err(|_| err(ln, format!("non-numeric {name} value `{}`", fields[k])))?;
        if !v.is_finite() {
            return Err(err(ln, format!("non-finite {name} value `{}`", fields[k])));
        }
        vals[k] = v;
    }
    Ok(vals)
}

/// A row's sigma field: finite and > 0.
fn read_sigma(field: &str, ln: usize, err: LineError<'_>) -> Result<f64> {
    let v: f64 = field
        .parse()
        .map_err(|_| err(ln, format!("non-numeric sigma value `{field}`")))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(err(
            ln,
            format!(
                "sigma value `{field}` must be finite and > 0 (the 1-sigma phase noise of the row)"
            ),
        ));
    }
    Ok(v)
}

/// The unwrapped phase of a raw column. Wrapped column: every value within one 2 pi band
/// and at least one jump >= pi. Refused where a step (after wrapping) reaches pi, or runs
/// against the phase's direction by more than pi/2 (an aliased step >= pi).
fn unwrap_phase(raw: &[f64], lines_of: &[usize], err: LineError<'_>) -> Result<Vec<f64>> {
    // Wrapped column: every value within one 2 pi band and at least one jump >= pi.
    let (lo, hi) = raw
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let jumps = raw.windows(2).any(|w| (w[1] - w[0]).abs() >= PI);
    let wrapped = jumps && hi - lo <= 2.0 * PI * (1.0 + 1e-9);
    let mut steps = Vec::with_capacity(raw.len() - 1);
    for k in 1..raw.len() {
        let d = raw[k] - raw[k - 1];
        let s = if wrapped { wrap(d) } else { d };
        if s.abs() >= PI {
            // a step that overflows f64 (phases near +-1.8e308) is named by its two values
            let step = if s.is_finite() {
                format!("{s:.4} rad")
            } else {
                format!("from {:e} to {:e}", raw[k - 1], raw[k])
            };
            return Err(err(
                lines_of[k],
                format!(
                    "phase step {step} >= pi from the previous row: sampling too coarse to unwrap"
                ),
            ));
        }
        steps.push(s);
    }
    // A step against the dominant direction by more than pi/2 is an aliased step >= pi.
    let net: f64 = steps.iter().sum();
    for (k, &s) in steps.iter().enumerate() {
        if s.abs() > PI / 2.0 && s * net < 0.0 {
            return Err(err(lines_of[k + 1], format!("phase step {s:.4} rad runs against the phase's direction (a step >= pi aliased by wrapping): sampling too coarse to unwrap")));
        }
    }
    let mut phase = Vec::with_capacity(raw.len());
    phase.push(raw[0]);
    for s in steps {
        let p = *phase.last().unwrap() + s;
        phase.push(p);
    }
    Ok(phase)
}

/// The number of nodes `x <= t` of an increasing `ts` (`partition_point`, the same answer):
/// searched outward from where `t` would fall on evenly spaced nodes, then by bisection
/// within the bracket found. A model asks at every window end, and a truth history holds
/// 10^5 and more nearly even samples: a plain bisection over them was 4% of a landscape cell,
/// in cache misses.
fn count_at_most(ts: &[f64], t: f64) -> usize {
    let n = ts.len();
    if n < 2 || !(t >= ts[0] && t <= ts[n - 1]) {
        return ts.partition_point(|&x| x <= t);
    }
    let g = (((t - ts[0]) / (ts[n - 1] - ts[0])) * (n - 1) as f64) as usize;
    let g = g.min(n - 1);
    // [lo, hi): every node before lo is <= t, and ts[hi] > t (or hi = n)
    let (mut lo, mut hi);
    let mut step = 1;
    if ts[g] <= t {
        lo = g + 1;
        loop {
            hi = lo + step;
            if hi >= n {
                hi = n;
                break;
            }
            if ts[hi] > t {
                break;
            }
            lo = hi + 1;
            step *= 2;
        }
    } else {
        hi = g;
        loop {
            let c = hi.saturating_sub(step);
            if ts[c] <= t {
                lo = c + 1;
                break;
            }
            hi = c;
            if c == 0 {
                lo = 0;
                break;
            }
            step *= 2;
        }
    }
    let hi = hi.max(lo);
    lo + ts[lo..hi].partition_point(|&x| x <= t)
}

/// Derivative at node `i` of the polynomial through the (up to) 5 nearest nodes: O(h^4).
fn node_slope(t: &[f64], y: &[f64], i: usize) -> f64 {
    let n = t.len();
    let m = 5.min(n);
    let start = i.saturating_sub(m / 2).min(n - m);
    let (xs, ys) = (&t[start..start + m], &y[start..start + m]);
    let ii = i - start;
    // Barycentric weights; differentiation matrix row D_ij = (w_j / w_i) / (x_i - x_j).
    let mut w = [0.0; 5];
    for j in 0..m {
        w[j] = 1.0
            / (0..m)
                .filter(|&k| k != j)
                .map(|k| xs[j] - xs[k])
                .product::<f64>();
    }
    (0..m)
        .filter(|&j| j != ii)
        .map(|j| (w[j] / w[ii]) / (xs[ii] - xs[j]) * (ys[j] - ys[ii]))
        .sum()
}

/// CSV text `t,phase` with shortest round-trip representations (pairs up to the shorter).
pub fn to_csv_string(t: &[f64], phase: &[f64]) -> String {
    let mut s = String::from("t,phase\n");
    for (a, b) in t.iter().zip(phase) {
        s.push_str(&format!("{a:e},{b:e}\n"));
    }
    s
}

/// CSV text `t,phase,sigma` with shortest round-trip representations (rows up to the
/// shortest column).
pub fn to_csv_string_sigma(t: &[f64], phase: &[f64], sigma: &[f64]) -> String {
    let mut s = String::from("t,phase,sigma\n");
    for ((a, b), c) in t.iter().zip(phase).zip(sigma) {
        s.push_str(&format!("{a:e},{b:e},{c:e}\n"));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Write `t,phase` atomically; an error on unequal lengths or non-finite values.
    fn write_csv(path: &Path, t: &[f64], phase: &[f64]) -> Result<()> {
        if t.len() != phase.len() {
            return Err(Error::msg(format!(
                "write {}: {} times but {} phases",
                path.display(),
                t.len(),
                phase.len()
            )));
        }
        if let Some(i) = (0..t.len()).find(|&i| !t[i].is_finite() || !phase[i].is_finite()) {
            return Err(Error::msg(format!(
                "write {}: non-finite value in row {i} (t = {}, phase = {})",
                path.display(),
                t[i],
                phase[i]
            )));
        }
        crate::output::atomic_write(path, to_csv_string(t, phase).as_bytes())
    }

    fn csv(rows: &[(f64, f64)]) -> String {
        let mut s = String::from("t,phase\n");
        for (a, b) in rows {
            s.push_str(&format!("{a},{b}\n"));
        }
        s
    }

    fn good_rows(n: usize) -> Vec<(f64, f64)> {
        (0..n).map(|i| (i as f64 * 0.1, 0.5 * i as f64)).collect()
    }

    fn file_err(text: &str) -> (usize, String) {
        match PhaseHistory::parse(text, "data.csv") {
            Err(Error::File { file, line, why }) => {
                assert_eq!(file, "data.csv");
                let shown = Error::File {
                    file: file.clone(),
                    line,
                    why: why.clone(),
                }
                .to_string();
                assert!(shown.starts_with(&format!("data.csv:{line}:")), "{shown}");
                (line, why)
            }
            other => panic!("expected a file error, got {other:?}"),
        }
    }

    #[test]
    fn accepts_comments_whitespace_no_trailing_newline() {
        let mut text = String::from("\u{feff}# my data\n# more\n\n  T , Phase  \n");
        for (i, (a, b)) in good_rows(10).iter().enumerate() {
            text.push_str(&format!(" {a} ,\t{b} "));
            if i < 9 {
                text.push('\n');
            }
        }
        let h = PhaseHistory::parse(&text, "x").unwrap();
        assert_eq!(h.t.len(), 10);
        assert_eq!(h.phase[9], 4.5);
    }

    #[test]
    fn missing_or_wrong_header() {
        let (line, why) = file_err("# c\n0,1\n1,2\n");
        assert_eq!(line, 2);
        assert!(why.contains("header"), "{why}");
        let (line, why) = file_err("time,phase\n0,1\n");
        assert_eq!(line, 1);
        assert!(why.contains("`time,phase`"), "{why}");
        let (line, why) = file_err("# only comments\n");
        assert_eq!(line, 1);
        assert!(why.contains("missing header"), "{why}");
        let (_, why) = file_err("");
        assert!(why.contains("missing header"), "{why}");
    }

    #[test]
    fn wrong_field_count() {
        let mut text = csv(&good_rows(10));
        text.push_str("1.5,1,2\n");
        let (line, why) = file_err(&text);
        assert_eq!(line, 12);
        assert!(
            why.contains("expected 2 fields") && why.contains("found 3"),
            "{why}"
        );
    }

    #[test]
    fn non_numeric_is_quoted() {
        let text = "t,phase\n0,0\n0.1,abc\n";
        let (line, why) = file_err(text);
        assert_eq!(line, 3);
        assert!(why.contains("non-numeric phase value `abc`"), "{why}");
        let (line, why) = file_err("t,phase\n0,0\n,0.1\n");
        assert_eq!(line, 3);
        assert!(why.contains("non-numeric t value ``"), "{why}");
    }

    #[test]
    fn non_finite() {
        let (line, why) = file_err("t,phase\n0,0\n0.1,NaN\n");
        assert_eq!(line, 3);
        assert!(why.contains("non-finite phase value `NaN`"), "{why}");
        let (line, why) = file_err("t,phase\ninf,0\n");
        assert_eq!(line, 2);
        assert!(why.contains("non-finite t value `inf`"), "{why}");
    }

    /// Found by the fuzzer: `t = 5e-324` after `t = 0` made the interpolant's slope
    /// infinite and the phase at 0 NaN; such a step is refused with its row.
    #[test]
    fn subnormal_time_step_is_refused() {
        let mut rows = good_rows(10);
        rows[1].0 = rows[0].0 + 5e-324;
        let (line, why) = file_err(&csv(&rows));
        assert_eq!(line, 3);
        assert!(why.contains("cannot be interpolated"), "{why}");
    }

    #[test]
    fn t_not_increasing() {
        let mut rows = good_rows(10);
        rows[5].0 = rows[4].0;
        let (line, why) = file_err(&csv(&rows));
        assert_eq!(line, 7);
        assert!(why.contains("does not increase strictly"), "{why}");
    }

    #[test]
    fn coarse_step_unwrapped_column() {
        let mut rows = good_rows(10);
        for r in rows.iter_mut().skip(6) {
            r.1 += 3.0; // step from row 5 to 6: 3.5 rad
        }
        let (line, why) = file_err(&csv(&rows));
        assert_eq!(line, 8);
        assert!(why.contains("sampling too coarse to unwrap"), "{why}");
    }

    #[test]
    fn coarse_step_wrapped_column() {
        // Phase advancing 1 rad per row, wrapped, with one step of 4 rad (aliased to -2.28).
        let mut p = 0.0;
        let mut rows = Vec::new();
        for i in 0..12 {
            p += if i == 7 {
                4.0
            } else if i == 0 {
                0.0
            } else {
                1.0
            };
            rows.push((i as f64, wrap(p)));
        }
        let (line, why) = file_err(&csv(&rows));
        assert_eq!(line, 9);
        assert!(why.contains("sampling too coarse to unwrap"), "{why}");
    }

    #[test]
    fn too_few_rows() {
        let (line, why) = file_err(&csv(&good_rows(5)));
        assert_eq!(line, 6);
        assert!(why.contains("only 5 data rows"), "{why}");
    }

    #[test]
    fn wrapped_and_unwrapped_columns_agree() {
        let f = |t: f64| 2.3 * t + 0.1 * t * t;
        let rows_u: Vec<(f64, f64)> = (0..200)
            .map(|i| (i as f64 * 0.05, f(i as f64 * 0.05)))
            .collect();
        let rows_w: Vec<(f64, f64)> = rows_u.iter().map(|&(a, b)| (a, wrap(b))).collect();
        let hu = PhaseHistory::parse(&csv(&rows_u), "u").unwrap();
        let hw = PhaseHistory::parse(&csv(&rows_w), "w").unwrap();
        let off = hu.phase[0] - hw.phase[0];
        for (a, b) in hu.phase.iter().zip(&hw.phase) {
            assert!((a - b - off).abs() < 1e-9);
        }
        // Retrograde (decreasing) phases are fine too.
        let rows_r: Vec<(f64, f64)> = rows_u.iter().map(|&(a, b)| (a, wrap(-b))).collect();
        let hr = PhaseHistory::parse(&csv(&rows_r), "r").unwrap();
        assert!((hr.phase[199] - hr.phase[0] + (hu.phase[199] - hu.phase[0])).abs() < 1e-9);
    }

    fn max_err(n: usize) -> f64 {
        // Smooth phase on a non-uniform grid; error measured between and at samples.
        let f = |t: f64| 3.0 * t + 0.5 * (2.0 * t).sin() + 0.05 * t * t;
        let ts: Vec<f64> = (0..=n)
            .map(|i| {
                let u = i as f64 / n as f64;
                10.0 * (u + 0.05 * (2.0 * PI * u).sin())
            })
            .collect();
        let ph: Vec<f64> = ts.iter().map(|&t| f(t)).collect();
        let h = PhaseHistory::parse(&to_csv_string(&ts, &ph), "order").unwrap();
        let probes: Vec<f64> = (0..=3001).map(|i| 10.0 * i as f64 / 3001.0).collect();
        let many = h.phase_at_many(&probes);
        probes
            .iter()
            .zip(&many)
            .map(|(&t, v)| {
                let single = h.phase_at(t).unwrap();
                assert_eq!(Some(single), *v);
                (single - f(t)).abs()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn interpolation_is_fourth_order() {
        let (e1, e2, e3) = (max_err(80), max_err(160), max_err(320));
        let (o1, o2) = ((e1 / e2).log2(), (e2 / e3).log2());
        eprintln!("interpolation errors {e1:.2e} {e2:.2e} {e3:.2e}, orders {o1:.2} {o2:.2}");
        assert!(
            o1 > 3.7 && o2 > 3.7,
            "orders {o1} {o2} (errors {e1:e} {e2:e} {e3:e})"
        );
        assert!(e3 < 1e-6, "{e3:e}");
    }

    #[test]
    fn masked_outside_never_extrapolated() {
        let h = PhaseHistory::parse(&csv(&good_rows(10)), "m").unwrap();
        assert_eq!(h.phase_at(-1e-12), None);
        assert_eq!(h.phase_at(0.9 + 1e-9), None);
        assert_eq!(h.phase_at(f64::NAN), None);
        assert!((h.phase_at(0.9).unwrap() - 4.5).abs() < 1e-12);
        assert!((h.phase_at(0.0).unwrap()).abs() < 1e-12);
        let v = h.phase_at_many(&[-1.0, 0.05, 0.5, 2.0, 0.25]);
        assert_eq!(v[0], None);
        assert!((v[1].unwrap() - 0.25).abs() < 1e-12);
        assert!((v[2].unwrap() - 2.5).abs() < 1e-12);
        assert_eq!(v[3], None);
        assert!(
            (v[4].unwrap() - 1.25).abs() < 1e-12,
            "unsorted input still correct"
        );
    }

    #[test]
    fn new_validates_like_parse() {
        let t: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let p: Vec<f64> = t.iter().map(|x| 0.3 * x).collect();
        let h = PhaseHistory::new(&t, &p, "mem").unwrap();
        assert_eq!(h.phase, p);
        let mut tb = t.clone();
        tb[4] = 3.0;
        match PhaseHistory::new(&tb, &p, "mem") {
            Err(Error::File { line, why, .. }) => {
                assert_eq!(line, 6);
                assert!(why.contains("does not increase strictly"));
            }
            other => panic!("{other:?}"),
        }
        assert!(PhaseHistory::new(&t, &p[..5], "mem").is_err());
        // A hand-built history with too few points masks instead of panicking.
        let tiny = PhaseHistory {
            t: vec![1.0],
            phase: vec![],
            sigma: None,
            source: "x".into(),
        };
        assert_eq!(tiny.phase_at(1.0), None);
        assert_eq!(tiny.phase_at_many(&[1.0]), vec![None]);
        let two = PhaseHistory {
            t: vec![0.0, 1.0],
            phase: vec![0.0, 2.0],
            sigma: None,
            source: "x".into(),
        };
        assert!((two.phase_at(0.5).unwrap() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn csv_round_trip_exact() {
        let t: Vec<f64> = (0..20)
            .map(|i| (i as f64).sqrt() * std::f64::consts::E + 1e-300 * i as f64)
            .collect();
        let p: Vec<f64> = t.iter().map(|x| 1.0 / 3.0 * x + 1e-17).collect();
        let dir = std::env::temp_dir().join(format!("sinfonia-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("h.csv");
        write_csv(&path, &t, &p).unwrap();
        let h = PhaseHistory::read(&path).unwrap();
        assert_eq!(h.t, t);
        assert_eq!(h.phase, p);
        assert!(write_csv(&path, &t, &p[..3]).is_err());
        assert!(write_csv(&dir.join("no/such/dir.csv"), &t, &p).is_err());
        match PhaseHistory::read(&dir.join("missing.csv")) {
            Err(Error::File { file, .. }) => assert!(file.ends_with("missing.csv")),
            other => panic!("{other:?}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[cfg(test)]
mod sigma_tests {
    use super::*;

    fn grid(n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let t: Vec<f64> = (0..n).map(|i| 0.1 * i as f64 + 1e-3).collect();
        let p: Vec<f64> = t.iter().map(|x| 1.0 / 3.0 * x + 0.02 * x * x).collect();
        let s: Vec<f64> = (0..n).map(|i| 1e-2 * (1.0 + 0.1 * i as f64)).collect();
        (t, p, s)
    }

    fn sigma_err(text: &str) -> (usize, String) {
        match PhaseHistory::parse(text, "noisy.csv") {
            Err(Error::File { file, line, why }) => {
                assert_eq!(file, "noisy.csv");
                (line, why)
            }
            other => panic!("expected a file error, got {other:?}"),
        }
    }

    #[test]
    fn sigma_column_round_trip() {
        let (t, p, s) = grid(12);
        let text = to_csv_string_sigma(&t, &p, &s);
        assert!(text.starts_with("t,phase,sigma\n"));
        let h = PhaseHistory::parse(&text, "x").unwrap();
        assert_eq!(h.t, t);
        assert_eq!(h.phase, p);
        assert_eq!(h.sigma.as_deref(), Some(&s[..]));
        // header case-insensitive, comments and whitespace as for two columns
        let mut text2 = String::from("# noisy\n  T , Phase , SIGMA \n");
        for ((a, b), c) in t.iter().zip(&p).zip(&s) {
            text2.push_str(&format!(" {a} ,\t{b} , {c}\n"));
        }
        let h2 = PhaseHistory::parse(&text2, "y").unwrap();
        assert_eq!(h2.sigma.as_deref(), Some(&s[..]));
        // two columns: no sigma
        let h3 = PhaseHistory::parse(&to_csv_string(&t, &p), "z").unwrap();
        assert!(h3.sigma.is_none());
        assert!(PhaseHistory::new(&t, &p, "m").unwrap().sigma.is_none());
        // with_sigma
        let h4 = PhaseHistory::new(&t, &p, "m")
            .unwrap()
            .with_sigma(s.clone())
            .unwrap();
        assert_eq!(h4.sigma.as_deref(), Some(&s[..]));
    }

    #[test]
    fn sigma_stays_aligned_through_unwrapping() {
        // a wrapped phase column: sigma must follow its rows unchanged
        let n = 40;
        let t: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let p: Vec<f64> = t.iter().map(|x| wrap(1.1 * x)).collect();
        let s: Vec<f64> = (0..n).map(|i| 0.01 + 1e-3 * i as f64).collect();
        let h = PhaseHistory::parse(&to_csv_string_sigma(&t, &p, &s), "w").unwrap();
        assert_eq!(h.sigma.as_deref(), Some(&s[..]));
        assert!((h.phase[n - 1] - h.phase[0] - 1.1 * (n - 1) as f64).abs() < 1e-9);
    }

    #[test]
    fn bad_sigma_names_the_line_and_value() {
        let (t, p, s) = grid(10);
        for (bad, shown) in [
            ("0", "`0`"),
            ("-0.5", "`-0.5`"),
            ("nan", "`nan`"),
            ("inf", "`inf`"),
        ] {
            let mut text = String::from("t,phase,sigma\n");
            for i in 0..10 {
                let c = if i == 4 {
                    bad.to_string()
                } else {
                    s[i].to_string()
                };
                text.push_str(&format!("{},{},{c}\n", t[i], p[i]));
            }
            let (line, why) = sigma_err(&text);
            assert_eq!(line, 6, "{bad}: {why}");
            assert!(why.contains("sigma") && why.contains(shown), "{bad}: {why}");
            assert!(why.contains("> 0"), "{why}");
        }
        // non-numeric
        let (line, why) = sigma_err("t,phase,sigma\n0,0,0.1\n0.1,0.2,abc\n");
        assert_eq!(line, 3);
        assert!(why.contains("non-numeric sigma value `abc`"), "{why}");
        // a missing field: the expected count is named
        let (line, why) = sigma_err("t,phase,sigma\n0,0,0.1\n0.1,0.2\n");
        assert_eq!(line, 3);
        assert!(
            why.contains("expected 3 fields (t,phase,sigma)") && why.contains("found 2"),
            "{why}"
        );
        let (line, why) = sigma_err("t,phase,sigma\n0,0,0.1\n0.1,0.2,\n");
        assert_eq!(line, 3);
        assert!(why.contains("non-numeric sigma value ``"), "{why}");
        // a third field under a two-column header is still refused
        let (line, why) = sigma_err("t,phase\n0,0\n0.1,0.2,0.3\n");
        assert_eq!(line, 3);
        assert!(why.contains("expected 2 fields"), "{why}");
        // with_sigma: length and values
        let h = PhaseHistory::new(&t, &p, "m").unwrap();
        assert!(h.clone().with_sigma(s[..5].to_vec()).is_err());
        let mut sb = s.clone();
        sb[3] = -1.0;
        match h.with_sigma(sb) {
            Err(Error::File { line, why, .. }) => {
                assert_eq!(line, 5);
                assert!(why.contains("`-1`"), "{why}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn rescaled_round_trip() {
        let (t, p, s) = grid(16);
        let h = PhaseHistory::new(&t, &p, "src")
            .unwrap()
            .with_sigma(s.clone())
            .unwrap();
        let (tu, pu) = (1.37914e-2, 2.0);
        let r = h.rescaled(tu, pu);
        assert_eq!(r.source, "src");
        for i in 0..t.len() {
            assert_eq!(r.t[i], t[i] / tu);
            assert_eq!(r.phase[i], p[i] / pu);
            assert_eq!(r.sigma.as_ref().unwrap()[i], s[i] / pu);
        }
        let back = r.rescaled(1.0 / tu, 1.0 / pu);
        for i in 0..t.len() {
            assert!((back.t[i] - t[i]).abs() <= 1e-15 * t[i].abs());
            assert!((back.phase[i] - p[i]).abs() <= 1e-15 * p[i].abs());
            assert!((back.sigma.as_ref().unwrap()[i] - s[i]).abs() <= 1e-15 * s[i]);
        }
        // interpolation of the rescaled history is the rescaled interpolant
        let x = 0.55;
        let a = h.phase_at(x).unwrap() / pu;
        let b = r.phase_at(x / tu).unwrap();
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        assert!(PhaseHistory::new(&t, &p, "m")
            .unwrap()
            .rescaled(2.0, 1.0)
            .sigma
            .is_none());
    }
}

#[cfg(test)]
mod rate_tests {
    use super::*;

    #[test]
    fn rate_is_the_derivative_of_the_interpolant() {
        let t: Vec<f64> = (0..200)
            .map(|i| i as f64 * 0.05 + 0.001 * (i as f64).sin())
            .collect();
        let phase: Vec<f64> = t.iter().map(|x| 1.3 * x + 0.02 * x * x).collect();
        let h = PhaseHistory::new(&t, &phase, "mem").unwrap();
        for &x in &[0.3, 2.71, 7.77] {
            let (v, r) = h.phase_and_rate_at(x).unwrap();
            assert!((v - h.phase_at(x).unwrap()).abs() < 1e-13);
            let d = 1e-6;
            let fd = (h.phase_at(x + d).unwrap() - h.phase_at(x - d).unwrap()) / (2.0 * d);
            assert!((r - fd).abs() < 1e-7, "{r} vs {fd}");
            assert!((r - (1.3 + 0.04 * x)).abs() < 1e-6);
        }
        assert!(h.phase_and_rate_at(100.0).is_none());
    }

    /// The guided search counts as `partition_point` does: uneven, clustered and even nodes,
    /// queries on nodes, between them, at the ends and outside.
    #[test]
    fn guided_search_counts_like_partition_point() {
        let sets: Vec<Vec<f64>> = vec![
            (0..1000).map(|i| i as f64 * 0.25).collect(),
            (0..500).map(|i| (i as f64 * 0.01).powi(3)).collect(),
            (0..300)
                .map(|i| (i as f64).exp2().min(1e12) + i as f64)
                .collect(),
            vec![0.0, 1.0],
            vec![-3.0, -2.9, 5.0, 5.1, 5.2, 100.0],
        ];
        for ts in &sets {
            let (a, b) = (ts[0], ts[ts.len() - 1]);
            let mut qs: Vec<f64> = (0..=4001)
                .map(|i| a + (b - a) * i as f64 / 4001.0)
                .collect();
            qs.extend(ts.iter().copied());
            qs.extend(ts.windows(2).map(|w| 0.5 * (w[0] + w[1])));
            qs.extend([a - 1.0, b + 1.0, f64::NAN]);
            for q in qs {
                assert_eq!(
                    count_at_most(ts, q),
                    ts.partition_point(|&x| x <= q),
                    "t = {q} on {} nodes",
                    ts.len()
                );
            }
        }
    }

    /// The precomputed slopes give the per-query interpolant's bits, ends and nodes included.
    #[test]
    fn precomputed_slopes_give_the_same_bits() {
        let t: Vec<f64> = (0..60)
            .map(|i| i as f64 * 0.3 + 0.01 * (i as f64).cos())
            .collect();
        let phase: Vec<f64> = t.iter().map(|x| x.sin() + 0.7 * x).collect();
        let h = PhaseHistory::new(&t, &phase, "mem").unwrap();
        let slopes = h.node_slopes();
        let (t0, t1) = (t[0], t[t.len() - 1]);
        let mut qs: Vec<f64> = (0..=997)
            .map(|i| t0 + (t1 - t0) * i as f64 / 997.0)
            .collect();
        qs.extend_from_slice(&t);
        qs.extend_from_slice(&[t0 - 1e-9, t1 + 1e-9]);
        for q in qs {
            let a = h.phase_and_rate_at(q);
            let b = h.phase_and_rate_with(&slopes, q);
            assert_eq!(
                a.map(|(v, r)| (v.to_bits(), r.to_bits())),
                b.map(|(v, r)| (v.to_bits(), r.to_bits())),
                "t = {q}"
            );
        }
    }
}
