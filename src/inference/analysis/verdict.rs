//! The verdicts, one module for both kinds of data: noiseless fits ([`decide`]: physical
//! parameters, the residual against the forward model's floor, the vacuum null) and noisy
//! fits ([`decide_noise`]: convergence, the likelihood ratio's significance, chi^2/dof, the
//! physical range), with the physical range ([`physical_range`]) shared by both.

use crate::inference::config::schema::AuditSpec;

/// What the verdict is decided from (all RMS in rad).
#[derive(Clone, Debug, Default)]
pub struct VerdictInputs {
    /// The vacuum model against the data.
    pub signal: f64,
    /// The vacuum model against the vacuum truth.
    pub floor: f64,
    /// The model at the fitted point against the truth of the fitted force, where known.
    pub floor_at_fit: Option<f64>,
    /// The fitted model against the data.
    pub residual: f64,
    /// Whether the best run converged.
    pub converged: bool,
    /// Why the fitted parameters are unphysical (empty: physical).
    pub unphysical: Vec<String>,
    /// Known white phase noise on the data (free-rate fits with `[noise] sigma`): the floor
    /// becomes `sqrt(floor^2 + sigma^2)`, the RMS a correct model leaves, and the null a
    /// chi^2 test of the vacuum model ([`NULL_SIGMAS`]).
    pub noise: Option<NoiseFloor>,
}

/// White phase noise of `sigma` rad on `n` residuals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseFloor {
    pub sigma: f64,
    pub n: usize,
}

/// The null with known noise: the vacuum model's `chi^2 = n signal^2 / (floor^2 +
/// sigma^2)` within this many standard deviations, `sqrt(2 n)`, of its expectation `n`.
pub const NULL_SIGMAS: f64 = 3.0;

/// The verdict and its grounds.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// `null`, `inconclusive`, `not-converged`, `out-of-class` or `in-class`.
    pub verdict: &'static str,
    /// The floor the residual is audited against: the vacuum floor, or the floor at the
    /// fit where larger.
    pub audit_floor: f64,
    /// Residual / audit floor.
    pub ratio: f64,
    pub reasons: Vec<String>,
}

/// The verdict, a pure function of the floors, the signal, the fit and the audit settings:
/// - the vacuum model explains the data (signal <= `null_ratio` x floor): `null` if the
///   model resolves drags (floor <= `floor_max_rad`), else `inconclusive`;
/// - otherwise the fit decides: `in-class` if physical with a residual within `ratio_max` x
///   the audit floor (an unconverged run that already meets this keeps it: a longer run
///   can only lower the residual); an unconverged run that does not: `not-converged`;
///   a converged one: `out-of-class`.
pub fn decide(v: &VerdictInputs, a: &AuditSpec) -> Decision {
    let (signal, model_floor, residual) = (v.signal, v.floor, v.residual);
    // with known noise, the RMS a correct model leaves
    let floor = v
        .noise
        .map_or(model_floor, |nz| model_floor.hypot(nz.sigma));
    let audit_floor = v.floor_at_fit.map_or(floor, |f| f.max(floor));
    let ratio = residual / audit_floor;
    let physical = v.unphysical.is_empty();
    let fits = ratio <= a.ratio_max;
    let mut reasons = Vec::new();
    let null = match v.noise {
        None => signal <= a.null_ratio * floor,
        Some(nz) => {
            let n = nz.n.max(1) as f64;
            n * (signal / floor).powi(2) <= n + NULL_SIGMAS * (2.0 * n).sqrt()
        }
    };
    let verdict = if null {
        if model_floor <= a.floor_max_rad {
            reasons.push(match v.noise {
                None => format!(
                    "the vacuum model already fits the data to {signal:.3e} rad, within {} x its own floor {floor:.3e} rad: no significant drag",
                    a.null_ratio
                ),
                Some(nz) => format!(
                    "the vacuum model already fits the data to {signal:.3e} rad: chi^2/n = {:.4} against the noise sigma {:.3e} rad with the floor {model_floor:.3e} rad, within {NULL_SIGMAS} sigma of 1 ({} residuals): no significant drag",
                    (signal / floor).powi(2),
                    nz.sigma,
                    nz.n
                ),
            });
            "null"
        } else {
            reasons.push(format!(
                "the model's own vacuum error {model_floor:.3e} rad is not well below the signal {signal:.3e} rad (a null needs a floor <= audit.floor_max_rad = {} rad): it cannot tell a drag below ~{:.2e} rad",
                a.floor_max_rad,
                a.null_ratio * model_floor
            ));
            "inconclusive"
        }
    } else if !v.converged && !(fits && physical) {
        reasons.push(format!(
            "the best run stopped at its iteration limit with a residual {residual:.3e} rad ({ratio:.1} x the floor {audit_floor:.3e} rad){}: no verdict from an unconverged fit; raise the fit's iteration limits",
            if physical { String::new() } else { format!(" and {}", v.unphysical.join(", ")) }
        ));
        "not-converged"
    } else {
        if !physical {
            reasons.push(format!(
                "unphysical parameters: {}",
                v.unphysical.join(", ")
            ));
        }
        if !fits {
            reasons.push(format!(
                "residual {residual:.3e} rad is {ratio:.1} x the {} {audit_floor:.3e} rad (limit {}): the class cannot explain the data; the data do not match the spec's system, or the force is out of class",
                if v.noise.is_some() { "noise and forward-model floor" } else { "forward-model floor" },
                a.ratio_max
            ));
        }
        if reasons.is_empty() {
            reasons.push(format!(
                "physical parameters and a residual {ratio:.2} x the floor{}",
                if v.converged {
                    ""
                } else {
                    " (the best run stopped at its iteration limit, already within the floor)"
                }
            ));
            "in-class"
        } else {
            "out-of-class"
        }
    };
    Decision {
        verdict,
        audit_floor,
        ratio,
        reasons,
    }
}

/// The physical range `[lo, hi]` widened by the audit's tolerance (`p_tol` relative to each
/// end's magnitude, at least 1).
pub fn physical_range(a: &AuditSpec) -> [f64; 2] {
    let [pl, ph] = a.p_physical;
    [
        pl - a.p_tol * pl.abs().max(1.0),
        ph + a.p_tol * ph.abs().max(1.0),
    ]
}

/// Why an exponent `p` is unphysical, if it is: outside the audit's physical range widened
/// by its tolerance ([`physical_range`]). The one check of both verdicts.
pub fn p_outside_range(p: f64, a: &AuditSpec) -> Option<String> {
    let [pl, ph] = a.p_physical;
    let [tl, th] = physical_range(a);
    (!(p >= tl && p <= th)).then(|| {
        format!(
            "p = {p:.3} outside the physical range [{pl}, {ph}] (with its tolerance: [{tl}, {th}])"
        )
    })
}

/// What the noisy-data verdict is decided from.
#[derive(Clone, Debug, Default)]
pub struct NoiseVerdictInputs {
    pub converged: bool,
    /// Whether sigma is known (given or in the data), so chi^2/dof tests the model.
    pub sigma_known: bool,
    pub chi2_dof: f64,
    pub dof: usize,
    /// Of the likelihood ratio against the vacuum-only fit.
    pub significance: f64,
    /// Why the fitted parameters are unphysical (empty: physical).
    pub unphysical: Vec<String>,
    /// The vacuum priors' pulls at the optimum (name, pull in prior sigmas).
    pub pulls: Vec<(String, f64)>,
}

/// The verdict on noisy data, a pure function:
/// - the fit did not converge: `not-converged`;
/// - a vacuum parameter pulled beyond `prior_pull_max` prior sigmas: `out-of-class` (the
///   data demand a vacuum the prior excludes);
/// - sigma known and chi^2/dof above `1 + chi2_sigma sqrt(2/dof)`: `out-of-class` (drag and
///   vacuum together cannot explain the data down to their noise);
/// - the likelihood ratio below `detect_sigma`: `null`;
/// - unphysical parameters: `out-of-class`; otherwise `in-class`.
pub fn decide_noise(v: &NoiseVerdictInputs, a: &AuditSpec) -> (&'static str, Vec<String>) {
    let limit = 1.0 + a.chi2_sigma * (2.0 / v.dof.max(1) as f64).sqrt();
    let mut reasons = Vec::new();
    if !v.converged {
        reasons.push(
            "the joint fit stopped before converging: no verdict; raise fit.lm_iters".to_string(),
        );
        return ("not-converged", reasons);
    }
    let pulled: Vec<String> = v
        .pulls
        .iter()
        .filter(|(_, u)| !(u.abs() <= a.prior_pull_max))
        .map(|(n, u)| format!("{n} {u:+.1}"))
        .collect();
    if !pulled.is_empty() {
        reasons.push(format!(
            "the fit pulls the vacuum beyond its prior ({} prior sigma; limit audit.prior_pull_max = {}): the data demand a vacuum the prior excludes; the force is out of class, or the prior is wrong",
            pulled.join(", "),
            a.prior_pull_max
        ));
        return ("out-of-class", reasons);
    }
    if v.sigma_known && v.chi2_dof > limit {
        reasons.push(format!(
            "chi^2/dof = {:.4} exceeds {limit:.4} (1 + {} sqrt(2/dof)): drag and vacuum together cannot explain the data down to their noise; the force is out of class, or sigma is underestimated",
            v.chi2_dof, a.chi2_sigma
        ));
        if !v.unphysical.is_empty() {
            reasons.push(format!(
                "unphysical parameters: {}",
                v.unphysical.join(", ")
            ));
        }
        return ("out-of-class", reasons);
    }
    if v.significance < a.detect_sigma {
        reasons.push(format!(
            "the drag improves the fit by {:.2} sigma over the vacuum-only fit, below audit.detect_sigma = {}: no significant drag",
            v.significance, a.detect_sigma
        ));
        return ("null", reasons);
    }
    if !v.unphysical.is_empty() {
        reasons.push(format!(
            "unphysical parameters: {}",
            v.unphysical.join(", ")
        ));
        return ("out-of-class", reasons);
    }
    reasons.push(format!(
        "a {:.1} sigma drag with physical parameters{}",
        v.significance,
        if v.sigma_known {
            format!(" and chi^2/dof = {:.4} (within {limit:.4})", v.chi2_dof)
        } else {
            " (sigma fitted: chi^2/dof is 1 by construction, no goodness-of-fit audit)".to_string()
        }
    ));
    ("in-class", reasons)
}
