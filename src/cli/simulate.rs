//! `sinfonia simulate`: integrate the truth (DOP853, dense output) of the full force law and
//! write its unwrapped phase history `t,phase` every `dt` plus the end point.
//!
//! Tolerance: the default rtol is 1e-14 (SPEC 2). DOP853 accepts rtol > 2.3e-15
//! (`dop853::MIN_RTOL`); a smaller request is raised to just above it, and if the step size
//! underflows the rtol is doubled until the solve completes (at most 10 times). The rtol
//! actually used is printed on stderr when it differs and is in the JSON (`rtol`, with
//! `rtol_requested` and `rtol_clamped`). On the paper's system 1e-14 runs as requested.
//!
//! Units and noise (SPEC 6). `--units physical --mass M` writes times in seconds
//! (`t_code * T_u`, `T_u = (r0/M)^{3/2} M T_sun`), r0 from `--r0` or from `--f-gw0` (the
//! initial GW frequency); `--phase gw` (the default in physical units) writes the (2,2) GW
//! phase, twice the orbital one. `--noise SIGMA` adds seeded white Gaussian noise of 1-sigma
//! SIGMA (in the units of the written phase) and a `sigma` column. Any of these puts `#`
//! comment lines stating the units on top of the CSV; without them the output is the plain
//! `t,phase` in code units and orbital phase. `--dt` is always in code time units.

use crate::cli::write_stdout_bytes;
use crate::error::{Error, Result};
use crate::inference::config::schema::ForceSpec;
use crate::inference::model::likelihood::{check_source_span, source_time};
use crate::inference::stats::rng::standard_normals;
use crate::integrators::dop853::MIN_RTOL;
use crate::integrators::truth::Truth;
use crate::outln;
use crate::output::{atomic_write, check_writable};
use crate::physics::environment::Environment;
use crate::physics::system::{ForceLaw, System};
use crate::physics::units::{PhaseKind, Physical};
use std::fmt::Write as _;
use std::path::PathBuf;

/// Parse `--force` (see its help): `key=value` pairs into the fit spec's [`ForceSpec`] (so the
/// same serde types reject an unknown kind or field), then resolved and checked by
/// [`ForceSpec::environment`]. Errors name `--force` and the field.
pub fn parse_force(s: &str) -> Result<Environment<f64>> {
    use toml::{Table, Value};
    let bad = |why: String| Error::msg(format!("--force {s:?}: {why}"));
    let mut pairs = Vec::new();
    for item in s.split(',') {
        let item = item.trim();
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| bad(format!("`{item}` is not key=value")))?;
        let (k, v) = (k.trim(), v.trim());
        if k.is_empty() || v.is_empty() {
            return Err(bad(format!("`{item}` needs a key and a value")));
        }
        if pairs.iter().any(|(q, _)| *q == k) {
            return Err(bad(format!("`{k}` is given twice")));
        }
        pairs.push((k, v));
    }
    let edge = pairs.iter().any(|&(k, v)| k == "kind" && v == "edge");
    let (mut top, mut inner) = (Table::new(), Table::new());
    for (k, v) in pairs {
        let value = if k == "kind" || k == "inner" {
            Value::String(v.to_string())
        } else {
            Value::Float(
                v.parse::<f64>()
                    .map_err(|_| Error::domain(&format!("--force {k}"), v, "must be a number"))?,
            )
        };
        match (edge, k) {
            (true, "inner") => {
                inner.insert("kind".into(), value);
            }
            (true, "kind" | "r_edge" | "w") | (false, _) => {
                top.insert(k.into(), value);
            }
            (true, _) => {
                inner.insert(k.into(), value);
            }
        }
    }
    if edge && !inner.is_empty() {
        top.insert("inner".into(), Value::Table(inner));
    }
    let spec: ForceSpec = Value::Table(top)
        .try_into()
        .map_err(|e: toml::de::Error| bad(e.message().trim().to_string()))?;
    spec.environment().map_err(|e| match e {
        Error::Domain { name, value, why } => Error::Domain {
            name: format!("--force {name}"),
            value,
            why,
        },
        e => e,
    })
}

/// Most CSV rows `simulate` will write (guards against a tiny `--dt`).
const MAX_ROWS: f64 = 5e7;

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Symmetric mass ratio, in (0, 1/4].
    #[arg(long, default_value_t = 0.25, allow_hyphen_values = true)]
    pub nu: f64,
    /// Initial separation in units of M (> 6, outside the ISCO).
    #[arg(long, default_value_t = 100.0, allow_hyphen_values = true)]
    pub r0: f64,
    /// Drag strength kappa of `a = -kappa r^-p v` (SPEC units; the paper's is 3e-8). Needs --p.
    #[arg(long, allow_hyphen_values = true, requires = "p")]
    pub kappa: Option<f64>,
    /// Drag power p (the paper's is 1). Needs --kappa.
    #[arg(long, allow_hyphen_values = true, requires = "kappa")]
    pub p: Option<f64>,
    /// Radial term beta >= 0 of `a = -beta r^-3/2 q/r`, an inward force (the paper's is 5e-4).
    #[arg(long, allow_hyphen_values = true)]
    pub beta: Option<f64>,
    /// Line-of-sight acceleration a_los of the binary's centre of mass, code units (1 / T_u,
    /// whatever --units; physical: a_los = (a / c) T_u): the row at observer time t holds the
    /// source phase at tau, t = tau + a_los tau^2 / 2 (SPEC 7). Default 0 (none).
    #[arg(long = "a-los", allow_hyphen_values = true)]
    pub a_los: Option<f64>,
    /// Environment force (SPEC 7) added to --kappa/--p/--beta, as comma-separated key=value
    /// pairs with the field names of a fit spec's `[data] force`:
    /// `kind=ostriker,A=..,alpha=..,c_s=..,ln_lambda=..[,delta=0.05]`; `kind=eddington,rate=..`;
    /// `kind=bondi,B=..,alpha=..`; `kind=torque,K=..,p=..` or `kind=torque,C=..,beta=..,gamma=..`;
    /// `kind=edge,r_edge=..,w=..,inner=drag,kappa=..,p=..` (or `inner=ostriker` with its
    /// fields): for an edge every key but kind, r_edge, w, inner belongs to the inner medium.
    #[arg(long, value_name = "KEY=VALUE,...", allow_hyphen_values = true)]
    pub force: Option<String>,
    /// End of the span as a fraction of t_coal, in (0, 1).
    #[arg(long, default_value_t = 0.9, allow_hyphen_values = true)]
    pub frac: f64,
    /// DOP853 relative tolerance (atol = 1e-3 rtol).
    #[arg(long, default_value_t = 1e-14, allow_hyphen_values = true)]
    pub rtol: f64,
    /// Output spacing in code time units (T_u = sqrt(r0^3/M)), whatever --units. Default:
    /// T_isco, or less where the phase would advance by more than pi/4 per row at the end of
    /// the span (short spans near the ISCO, small r0).
    #[arg(long, allow_hyphen_values = true)]
    pub dt: Option<f64>,
    /// Units of the written times: `code` (T_u) or `physical` (seconds; needs --mass).
    #[arg(long, value_enum, default_value_t = Units::Code)]
    pub units: Units,
    /// Total mass M in solar masses (finite, > 0). Only with --units physical.
    #[arg(long, allow_hyphen_values = true)]
    pub mass: Option<f64>,
    /// Initial GW frequency in Hz, instead of --r0 (r0 = (M pi f)^{-2/3} M). Only with
    /// --units physical.
    #[arg(long = "f-gw0", allow_hyphen_values = true, conflicts_with = "r0")]
    pub f_gw0: Option<f64>,
    /// Which phase to write: `orbital`, or `gw` (the (2,2) GW phase, 2x orbital). Default:
    /// orbital in code units, gw in physical units.
    #[arg(long, value_enum)]
    pub phase: Option<PhaseArg>,
    /// Add white Gaussian noise of 1-sigma SIGMA (finite, > 0) to the phase, in rad of the
    /// written phase (orbital, or GW with --phase gw); the CSV gains a `sigma` column.
    #[arg(long, value_name = "SIGMA", allow_hyphen_values = true)]
    pub noise: Option<f64>,
    /// Seed of the noise draws (default 1). Only with --noise.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the CSV here (atomically) instead of stdout.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print a JSON summary on stdout (the CSV then goes only to --out).
    #[arg(long)]
    pub json: bool,
}

/// The units of the written times.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Units {
    /// Code units: times in T_u = sqrt(r0^3 / M).
    #[default]
    Code,
    /// Seconds (needs --mass).
    Physical,
}

impl Units {
    fn name(self) -> &'static str {
        match self {
            Units::Code => "code",
            Units::Physical => "physical",
        }
    }
}

/// The phase written (`--phase`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PhaseArg {
    /// The orbital phase atan2(y, x).
    Orbital,
    /// The (2,2) gravitational-wave phase, twice the orbital one.
    Gw,
}

impl From<PhaseArg> for PhaseKind {
    fn from(p: PhaseArg) -> PhaseKind {
        match p {
            PhaseArg::Orbital => PhaseKind::Orbital,
            PhaseArg::Gw => PhaseKind::Gw,
        }
    }
}

/// A number as a message shows it: plain when moderate, else in exponent form (so that
/// `--dt 1e-300` is not printed with 300 digits).
fn show(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-4..1e15).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn finite(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::domain(name, show(v), "must be a finite number"))
    }
}

/// The validated inputs.
struct Plan {
    sys: System,
    law: ForceLaw<f64>,
    t_end: f64,
    /// `None`: the default, chosen from the solved orbit ([`default_dt`]).
    dt: Option<f64>,
    rtol: f64,
    /// The binary in physical units (`--units physical`).
    phys: Option<Physical>,
    phase: PhaseKind,
    /// `(sigma, seed)` of `--noise`.
    noise: Option<(f64, u64)>,
    /// `--a-los` (0: none): the truth runs to `t_src`, the rows to `t_end`.
    a_los: f64,
    /// The source time of the last row, `tau(t_end)` (`t_end` without `--a-los`).
    t_src: f64,
}

impl Plan {
    /// Seconds per code time unit where physical, else 1.
    fn t_scale(&self) -> f64 {
        self.phys.map_or(1.0, |b| b.t_unit_s())
    }
}

/// The binary of `--units physical` (`None` in code units), and the flags that need it.
fn physical(a: &SimulateArgs) -> Result<Option<Physical>> {
    if a.units == Units::Code {
        if let Some(m) = a.mass {
            return Err(Error::domain(
                "mass",
                show(m),
                "--mass is only used with --units physical (code units have no mass scale)",
            ));
        }
        if let Some(f) = a.f_gw0 {
            return Err(Error::domain(
                "f-gw0",
                show(f),
                "--f-gw0 is only used with --units physical (code units start at r0 = --r0)",
            ));
        }
        return Ok(None);
    }
    let m = a.mass.ok_or_else(|| {
        Error::msg("--units physical needs --mass M (the total mass in solar masses), none given")
    })?;
    if !(m.is_finite() && m > 0.0) {
        return Err(Error::domain(
            "mass",
            show(m),
            "--mass (the total mass in solar masses) must be finite and > 0",
        ));
    }
    finite("nu", a.nu)?;
    match a.f_gw0 {
        Some(f) => {
            if !(f.is_finite() && f > 0.0) {
                return Err(Error::domain(
                    "f-gw0",
                    show(f),
                    "--f-gw0 (the initial GW frequency in Hz) must be finite and > 0",
                ));
            }
            let b = Physical::from_f_gw0(m, a.nu, f)?;
            if !(b.r0.is_finite() && b.r0 > 6.0) {
                return Err(Error::domain(
                    "f-gw0",
                    show(f),
                    &format!(
                        "gives r0 = {} M at M = {} Msun, not outside the ISCO (r0 > 6 M): lower --f-gw0",
                        show(b.r0),
                        show(m)
                    ),
                ));
            }
            Ok(Some(b))
        }
        None => Ok(Some(Physical::new(m, a.nu, a.r0)?)),
    }
}

fn plan(a: &SimulateArgs) -> Result<Plan> {
    let noise = match (a.noise, a.seed) {
        (Some(s), seed) => {
            if !(s.is_finite() && s > 0.0) {
                return Err(Error::domain(
                    "noise",
                    show(s),
                    "--noise SIGMA (the 1-sigma phase noise, rad) must be finite and > 0",
                ));
            }
            Some((s, seed.unwrap_or(1)))
        }
        (None, Some(seed)) => {
            return Err(Error::domain(
                "seed",
                seed,
                "--seed only seeds the noise: give --noise SIGMA too",
            ))
        }
        (None, None) => None,
    };
    let phys = physical(a)?;
    let phase: PhaseKind = match (a.phase, phys) {
        (Some(p), _) => p.into(),
        (None, Some(_)) => PhaseKind::Gw,
        (None, None) => PhaseKind::Orbital,
    };
    let r0 = phys.map_or(a.r0, |b| b.r0);
    finite("nu", a.nu)?;
    finite("r0", r0)?;
    let sys = System::new(a.nu, r0).map_err(|e| match e {
        Error::Domain { name, why, .. } => Error::Domain {
            value: show(if name == "nu" { a.nu } else { r0 }),
            name,
            why,
        },
        e => e,
    })?;
    // nu underflows the coupling on its own only where r0^-2.5 is itself representable
    let r_part = r0.powf(-2.5);
    if !(sys.eps > 0.0 && sys.eps.is_normal()) && r_part > 0.0 && r_part.is_normal() {
        return Err(Error::domain(
            "nu",
            show(a.nu),
            &format!(
                "too small: the radiation coupling nu r0^-2.5 = {} underflows f64 (coalescence time not representable)",
                show(sys.eps)
            ),
        ));
    }
    if !(sys.t_coal.is_finite() && sys.t_isco > 0.0) {
        return Err(Error::domain(
            "r0",
            show(r0),
            "too large: the coalescence time or the ISCO period is not representable in f64",
        ));
    }
    let frac = finite("frac", a.frac)?;
    if !(frac > 0.0 && frac < 1.0) {
        return Err(Error::domain(
            "frac",
            show(frac),
            "the span is frac * t_coal with frac in (0, 1)",
        ));
    }
    let rtol = finite("rtol", a.rtol)?;
    if !(rtol > 0.0 && rtol < 1.0) {
        return Err(Error::domain("rtol", show(rtol), "must lie in (0, 1)"));
    }
    let dt = match a.dt {
        Some(d) => {
            finite("dt", d)?;
            if !(d > 0.0) {
                return Err(Error::domain(
                    "dt",
                    show(d),
                    "the output spacing must be > 0",
                ));
            }
            Some(d)
        }
        None => None,
    };
    let t_end = sys.t_end(frac);
    check_rows(t_end, frac, dt.unwrap_or(sys.t_isco))?;
    let mut law = sys.vacuum();
    match (a.kappa, a.p) {
        (Some(k), Some(p)) => {
            finite("kappa", k)?;
            finite("p", p)?;
            if k < 0.0 {
                return Err(Error::domain(
                    "kappa",
                    show(k),
                    "a drag strength must be >= 0",
                ));
            }
            law = law.with_drag(k, p);
        }
        (Some(k), None) => {
            return Err(Error::domain(
                "kappa",
                show(k),
                "--kappa needs --p (the drag is -kappa r^-p v)",
            ))
        }
        (None, Some(p)) => {
            return Err(Error::domain(
                "p",
                show(p),
                "--p needs --kappa (the drag is -kappa r^-p v)",
            ))
        }
        (None, None) => {}
    }
    if let Some(b) = a.beta {
        finite("beta", b)?;
        if b < 0.0 {
            // as the spec's data.beta: the radial term is an inward force
            return Err(Error::domain(
                "beta",
                show(b),
                "must be finite and >= 0 (the radial term -beta r^-3/2 q/r pulls inward)",
            ));
        }
        law = law.with_radial(b);
    }
    if let Some(f) = &a.force {
        law = law.with_env(parse_force(f)?);
    }
    let a_los = match a.a_los {
        Some(v) => {
            finite("a-los", v)?;
            if let Err(e) = check_source_span(v, &[0.0, t_end], "a-los") {
                return Err(Error::domain(
                    "a-los",
                    show(v),
                    &format!(
                        "the observer time t must map to a source time (t = tau + a_los tau^2 / 2 needs 1 + 2 a_los t > 0 up to t_end = {}): {e}",
                        show(t_end)
                    ),
                ));
            }
            v
        }
        None => 0.0,
    };
    let t_src = if a_los == 0.0 {
        t_end
    } else {
        source_time(t_end, a_los).max(t_end)
    };
    if !(t_src < sys.t_coal) {
        return Err(Error::domain(
            "a-los",
            show(a_los),
            &format!(
                "the last row's source time tau(t_end) = {} lies past coalescence (t_coal = {}): lower |--a-los| or --frac",
                show(t_src),
                show(sys.t_coal)
            ),
        ));
    }
    Ok(Plan {
        sys,
        law,
        t_end,
        dt,
        rtol,
        phys,
        phase,
        noise,
        a_los,
        t_src,
    })
}

/// Refuse a spacing that would write more than [`MAX_ROWS`] rows.
fn check_rows(t_end: f64, frac: f64, dt: f64) -> Result<()> {
    if t_end / dt > MAX_ROWS {
        return Err(Error::domain(
            "dt",
            show(dt),
            &format!(
                "the span 0 .. {} ({} t_coal) would write {:.3e} rows (limit {MAX_ROWS:.0e}); raise --dt or lower --frac",
                show(t_end),
                show(frac),
                t_end / dt
            ),
        ));
    }
    Ok(())
}

/// The default output spacing: T_isco, unless the angular rate `L / r^2` at the end of the
/// span (the fastest point of an inspiral) would advance the phase by more than pi/4 per
/// row; then `(pi/4) / rate`. On the paper's system (r0 = 100, frac 0.9) the end rate times
/// T_isco is 0.22 rad, so the default stays T_isco.
fn default_dt(sys: &System, truth: &Truth) -> f64 {
    let z = truth.z_end();
    let rate = crate::physics::system::ang_mom(&z).abs() / (z[0] * z[0] + z[1] * z[1]);
    let limit = std::f64::consts::FRAC_PI_4;
    if rate.is_finite() && rate * sys.t_isco > limit {
        limit / rate
    } else {
        sys.t_isco
    }
}

/// Solve at `rtol`, raised if f64 cannot hold it. Returns the truth and the rtol used.
fn solve_clamped(p: &Plan) -> Result<(Truth, f64)> {
    let mut rtol = p.rtol.max(MIN_RTOL * 1.0001);
    for _ in 0..10 {
        match Truth::solve(&p.sys, &p.law, p.t_src, rtol) {
            Ok(t) => return Ok((t, rtol)),
            Err(Error::Stall { .. }) => rtol *= 2.0,
            Err(Error::Escape {
                t: Some(t),
                r,
                energy,
            }) if r < 1.0 && p.law.radial.is_some_and(|b| b > 0.0) => {
                // an inward force that overwhelms gravity raises the Kepler energy while the
                // orbit falls in: it is no escape
                return Err(Error::msg(format!(
                    "the truth did not reach the requested end t = {} ({} t_coal): the orbit left the near-Kepler regime at t = {t:.6}: the Kepler energy became non-negative (E = {energy:.3e}) while it fell inward to r = {r:.6} under the inward radial force (beta = {}); beta is far too large for a perturbation of the Kepler orbit",
                    p.t_src,
                    p.t_src / p.sys.t_coal,
                    show(p.law.radial.unwrap_or(0.0))
                )));
            }
            Err(e @ (Error::Plunge { .. } | Error::Escape { .. } | Error::NonFinite { .. })) => {
                return Err(Error::msg(format!(
                    "the truth did not reach the requested end t = {} ({} t_coal): {e}",
                    p.t_src,
                    p.t_src / p.sys.t_coal
                )))
            }
            Err(e) => return Err(e),
        }
    }
    Err(Error::msg(format!(
        "DOP853 could not complete the span at any rtol up to {rtol:.3e}"
    )))
}

/// The `#` lines on top of the CSV: the units, the phase and the noise (empty for the
/// default code units, orbital phase, no noise: that output is plain `t,phase`).
fn comment(p: &Plan) -> String {
    if p.phys.is_none() && p.phase == PhaseKind::Orbital && p.noise.is_none() && p.a_los == 0.0 {
        return String::new();
    }
    let units = match p.phys {
        Some(b) => format!(
            "units physical (t in s, M = {} Msun, nu = {}, r0 = {} M, T_u = {} s)",
            b.mass_msun,
            p.sys.nu,
            b.r0,
            b.t_unit_s()
        ),
        None => format!(
            "units code (t in T_u = sqrt(r0^3/M), nu = {}, r0 = {} M)",
            p.sys.nu, p.sys.r0
        ),
    };
    let phase = match p.phase {
        PhaseKind::Orbital => "phase orbital".to_string(),
        PhaseKind::Gw => "phase gw (2x orbital)".to_string(),
    };
    let noise = match p.noise {
        Some((s, seed)) => format!(", noise sigma {s} rad, seed {seed}"),
        None => String::new(),
    };
    let accel = if p.a_los == 0.0 {
        String::new()
    } else {
        format!(
            ", a_los {} per T_u (observer time t = tau + a_los tau^2 / 2)",
            p.a_los
        )
    };
    format!("# sinfonia simulate: {units}, {phase}{noise}{accel}\n")
}

/// The rows `t, phase[, sigma]`: every `dt` (code units) from 0, then the end point, in the
/// plan's units and phase (the noise added where asked).
fn rows(p: &Plan, truth: &Truth, dt: f64) -> Result<Rows> {
    // the rows' observer times end at the span's end; the truth, with --a-los < 0, past it
    let t_end = if p.a_los == 0.0 {
        truth.t_end()
    } else {
        p.t_end
    };
    let below = |k: u64| (k as f64 * dt) < t_end * (1.0 - 1e-12);
    // the rows: every k with k dt below the end, then the end point
    let mut n = 0u64;
    while below(n) {
        n += 1;
    }
    let rows = n as usize + 1;
    let draws = p.noise.map(|(_, seed)| standard_normals(seed, rows));
    let (ts, ps) = (p.t_scale(), p.phase.per_orbital());
    let mut out = Rows {
        t: Vec::with_capacity(rows),
        phase: Vec::with_capacity(rows),
        sigma: p.noise.map(|_| Vec::with_capacity(rows)),
    };
    for i in 0..rows {
        let t = if i + 1 < rows { i as f64 * dt } else { t_end };
        let tau = if p.a_los == 0.0 {
            t
        } else {
            source_time(t, p.a_los)
        };
        let phase = truth.phase_at(tau)? * ps;
        out.t.push(if p.phys.is_some() { t * ts } else { t });
        match (p.noise, &draws, out.sigma.as_mut()) {
            (Some((sigma, _)), Some(z), Some(sv)) => {
                out.phase.push(phase + sigma * z[i]);
                sv.push(sigma);
            }
            _ => out.phase.push(phase),
        }
    }
    Ok(out)
}

struct Rows {
    t: Vec<f64>,
    phase: Vec<f64>,
    sigma: Option<Vec<f64>>,
}

/// The CSV `t,phase` (or `t,phase,sigma` with noise) of a simulation (shortest round-trip
/// floats), with its comment line.
pub fn csv_text(s: &Simulation) -> String {
    let mut out = String::with_capacity(s.t.len() * if s.sigma.is_some() { 60 } else { 40 } + 200);
    out.push_str(&s.comment);
    match &s.sigma {
        Some(sig) => {
            out.push_str("t,phase,sigma\n");
            for ((t, ph), sg) in s.t.iter().zip(&s.phase).zip(sig) {
                let _ = writeln!(out, "{t},{ph},{sg}");
            }
        }
        None => {
            out.push_str("t,phase\n");
            for (t, ph) in s.t.iter().zip(&s.phase) {
                let _ = writeln!(out, "{t},{ph}");
            }
        }
    }
    out
}

/// A solved simulation: the rows `simulate` writes (times in the chosen units, the chosen
/// phase, the noise added) and the report `--json` prints.
pub struct Simulation {
    pub t: Vec<f64>,
    pub phase: Vec<f64>,
    /// The per-row sigma (with `--noise`).
    pub sigma: Option<Vec<f64>>,
    /// The CSV's `#` comment line (empty for plain code units, orbital phase, no noise).
    pub comment: String,
    /// What `--json` prints.
    pub report: serde_json::Value,
}

/// `sinfonia simulate` without writing anything: validate the arguments, solve the truth,
/// sample it; the errors are the command's (`a.out` and `a.json` are only recorded). For
/// library callers (the Python package, `python/`).
pub fn simulate(a: &SimulateArgs) -> Result<Simulation> {
    let p = plan(a)?;
    solve(&p, a)
}

fn solve(p: &Plan, a: &SimulateArgs) -> Result<Simulation> {
    let (truth, rtol) = solve_clamped(p)?;
    let clamped = rtol != p.rtol;
    let dt = p.dt.unwrap_or_else(|| default_dt(&p.sys, &truth));
    check_rows(p.t_end, p.t_end / p.sys.t_coal, dt)?;
    let r = rows(p, &truth, dt)?;
    // the observer's end (the truth's own, or past it with --a-los < 0)
    let t_end = if p.a_los == 0.0 {
        truth.t_end()
    } else {
        p.t_end
    };
    let t_src = if p.a_los == 0.0 {
        t_end
    } else {
        p.t_src.min(truth.t_end())
    };
    let r_end = truth.r_at(t_src)?;
    let drag = p.law.drag;
    let mut j = serde_json::json!({
        "phase_end": truth.phase_at(t_src)?,
        "r_end": r_end,
        "t_end": t_end,
        "frac": t_end / p.sys.t_coal,
        "nfev": truth.nfev,
        "steps": truth.steps,
        "rejected": truth.rejected,
        "wall_s": truth.wall_s,
        "rtol": rtol,
        "rtol_requested": p.rtol,
        "rtol_clamped": clamped,
        "atol": truth.atol,
        "dt": dt,
        "rows": r.t.len(),
        "out": a.out.as_ref().map(|o| o.display().to_string()),
        "system": p.sys,
        "law": {
            "eps": p.law.eps,
            "kappa": drag.map(|d| d.kappa),
            "p": drag.map(|d| d.p),
            "beta": p.law.radial,
            "force": p.law.env,
        },
        "units": a.units.name(),
        "phase": p.phase.name(),
        "t_unit_s": p.phys.map(|b| b.t_unit_s()),
        "mass_msun": p.phys.map(|b| b.mass_msun),
        "noise_sigma": p.noise.map(|n| n.0),
        "seed": p.noise.map(|n| n.1),
    });
    if p.a_los != 0.0 {
        j["a_los"] = serde_json::json!(p.a_los);
        j["t_source_end"] = serde_json::json!(t_src);
    }
    if let Some(b) = p.phys {
        // f_GW of the circular orbit at the start (r = r0) and at the end radius
        j["f_gw_start_hz"] = serde_json::json!(b.f_gw0_hz());
        j["f_gw_end_hz"] = serde_json::json!(b.f_gw_hz(r_end));
        j["span_s"] = serde_json::json!(t_end * b.t_unit_s());
    }
    Ok(Simulation {
        t: r.t,
        phase: r.phase,
        sigma: r.sigma,
        comment: comment(p),
        report: j,
    })
}

pub fn run(a: &SimulateArgs) -> Result<()> {
    let p = plan(a)?;
    if let Some(path) = &a.out {
        check_writable(path)?;
    }
    let s = solve(&p, a)?;
    if s.report["rtol_clamped"] == serde_json::Value::Bool(true) {
        errln!(
            "sinfonia: note: rtol {:e} is not reachable in f64 by DOP853; used {:e}",
            p.rtol,
            s.report["rtol"].as_f64().unwrap_or(f64::NAN)
        );
    }
    let text = csv_text(&s);
    // the file first: a closed stdout must not lose it
    if let Some(path) = &a.out {
        atomic_write(path, text.as_bytes())?;
    }
    if a.json {
        outln!(
            "{}",
            serde_json::to_string_pretty(&s.report).map_err(|e| Error::msg(e.to_string()))?
        )?;
    } else if a.out.is_none() {
        write_stdout_bytes(text.as_bytes())?;
    }
    Ok(())
}
