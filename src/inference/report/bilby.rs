//! A [`Posterior`] as a bilby result file (`*_result.json`), so that bilby's tools
//! (`bilby.core.result.read_in_result`, `Result.plot_corner`, pesummary) read our samplers'
//! output. The layout is the one bilby 2.8's `Result.save_to_file(extension="json")` writes
//! (checked against bilby 2.8.2's `core/result.py` and `core/utils/io.py`):
//!
//! * top-level keys are `Result.__init__`'s keyword arguments: `label`, `outdir`, `sampler`,
//!   `log_evidence`, `log_evidence_err`, `log_noise_evidence`, `log_bayes_factor`, `priors`,
//!   `posterior`, `injection_parameters`, `meta_data`, `search_parameter_keys`,
//!   `fixed_parameter_keys`, `constraint_parameter_keys`, `sampling_time`,
//!   `parameter_labels`, `parameter_labels_with_unit`, `version`;
//! * `posterior` is a pandas DataFrame as bilby's JSON encoder writes one:
//!   `{"__dataframe__": true, "content": {column: [values...]}}`, one column per parameter,
//!   then `log_likelihood` and `log_prior` (and a constant column per fixed parameter with a
//!   [`Prior::DeltaFunction`] prior, as bilby adds them);
//! * `priors` is a `PriorDict`: `{name: prior, ..., "__prior_dict__": true, "__module__":
//!   "bilby.core.prior.dict", "__name__": "PriorDict"}`, each prior `{"__prior__": true,
//!   "__module__": "bilby.core.prior.analytical", "__name__": "Uniform", "kwargs": {...}}`;
//! * `sampling_time` is a `datetime.timedelta`: `{"__timedelta__": true,
//!   "__total_seconds__": s}`.
//!
//! Non-finite numbers: bilby itself writes `NaN` (not JSON) for an unknown evidence; we omit
//! the key instead, and bilby's `Result` then takes its default, `nan`. A `serde_json::Value`
//! cannot hold a non-finite number at all: any non-finite sample, likelihood, prior bound or
//! injection value becomes `null` (pandas reads a `null` in a float column as `NaN`).
//! [`write_result`] refuses inputs with non-finite samples or prior bounds instead.

use crate::error::{Error, Result};
use crate::inference::sampling::Posterior;
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// A bilby prior (the analytical ones we use), with its `kwargs` as bilby names them.
#[derive(Clone, Debug, PartialEq)]
pub enum Prior {
    /// `bilby.core.prior.Uniform(minimum, maximum)`.
    Uniform { minimum: f64, maximum: f64 },
    /// `bilby.core.prior.LogUniform(minimum, maximum)` (needs `0 < minimum < maximum`).
    LogUniform { minimum: f64, maximum: f64 },
    /// `bilby.core.prior.TruncatedGaussian(mu, sigma, minimum, maximum)`.
    TruncatedGaussian {
        mu: f64,
        sigma: f64,
        minimum: f64,
        maximum: f64,
    },
    /// `bilby.core.prior.DeltaFunction(peak)`: a fixed parameter.
    DeltaFunction { peak: f64 },
}

/// The one mapping of our priors to bilby's: a normal prior is bilby's truncated Gaussian on
/// its support (an untruncated one on `(-inf, inf)`), a fixed one a delta function.
impl From<&crate::inference::model::priors::Prior> for Prior {
    fn from(p: &crate::inference::model::priors::Prior) -> Prior {
        use crate::inference::model::priors::Prior as P;
        match *p {
            P::Uniform { min, max } => Prior::Uniform {
                minimum: min,
                maximum: max,
            },
            P::LogUniform { min, max } => Prior::LogUniform {
                minimum: min,
                maximum: max,
            },
            P::Normal { mean, sigma, .. } => {
                let [lo, hi] = p.support();
                Prior::TruncatedGaussian {
                    mu: mean,
                    sigma,
                    minimum: lo,
                    maximum: hi,
                }
            }
            P::Fixed { value } => Prior::DeltaFunction { peak: value },
        }
    }
}

impl Prior {
    /// bilby's class name.
    pub fn class_name(&self) -> &'static str {
        match self {
            Prior::Uniform { .. } => "Uniform",
            Prior::LogUniform { .. } => "LogUniform",
            Prior::TruncatedGaussian { .. } => "TruncatedGaussian",
            Prior::DeltaFunction { .. } => "DeltaFunction",
        }
    }

    /// Why bilby would refuse these arguments, if it would.
    pub fn check(&self) -> std::result::Result<(), String> {
        let fin = |v: &[f64]| v.iter().all(|x| x.is_finite());
        match *self {
            Prior::Uniform { minimum, maximum } => {
                if !fin(&[minimum, maximum]) || minimum >= maximum {
                    return Err(format!(
                        "Uniform({minimum}, {maximum}) needs finite min < max"
                    ));
                }
            }
            Prior::LogUniform { minimum, maximum } => {
                if !fin(&[minimum, maximum]) || minimum <= 0.0 || minimum >= maximum {
                    return Err(format!(
                        "LogUniform({minimum}, {maximum}) needs finite 0 < min < max"
                    ));
                }
            }
            Prior::TruncatedGaussian {
                mu,
                sigma,
                minimum,
                maximum,
            } => {
                if !fin(&[mu, sigma, minimum, maximum]) || sigma <= 0.0 || minimum >= maximum {
                    return Err(format!(
                        "TruncatedGaussian({mu}, {sigma}, {minimum}, {maximum}) needs finite \
                         values, sigma > 0 and min < max"
                    ));
                }
            }
            Prior::DeltaFunction { peak } => {
                if !peak.is_finite() {
                    return Err(format!("DeltaFunction({peak}) needs a finite peak"));
                }
            }
        }
        Ok(())
    }

    /// The numeric keyword arguments, as bilby names them.
    pub fn kwargs(&self) -> Vec<(&'static str, f64)> {
        match *self {
            Prior::Uniform { minimum, maximum } | Prior::LogUniform { minimum, maximum } => {
                vec![("minimum", minimum), ("maximum", maximum)]
            }
            Prior::TruncatedGaussian {
                mu,
                sigma,
                minimum,
                maximum,
            } => vec![
                ("mu", mu),
                ("sigma", sigma),
                ("minimum", minimum),
                ("maximum", maximum),
            ],
            Prior::DeltaFunction { peak } => vec![("peak", peak)],
        }
    }

    /// The bilby JSON of this prior for parameter `name` (latex label = `name`).
    pub fn to_json(&self, name: &str) -> Value {
        let mut kw: Map<String, Value> = self
            .kwargs()
            .into_iter()
            .map(|(k, v)| (k.to_string(), num(v)))
            .collect();
        kw.insert("name".into(), json!(name));
        kw.insert("latex_label".into(), json!(name));
        kw.insert("unit".into(), Value::Null);
        if !matches!(self, Prior::DeltaFunction { .. }) {
            kw.insert("boundary".into(), Value::Null);
        }
        json!({
            "__prior__": true,
            "__module__": "bilby.core.prior.analytical",
            "__name__": self.class_name(),
            "kwargs": Value::Object(kw),
        })
    }
}

/// Everything in a bilby result besides the samples.
#[derive(Clone, Debug)]
pub struct ResultMeta {
    /// bilby's `label` (its files are `{outdir}/{label}_result.json`).
    pub label: String,
    pub outdir: String,
    /// Sampler name, e.g. `"sinfonia-ensemble"`, `"sinfonia-nested"`.
    pub sampler: String,
    /// `ln Z`; `None` (omitted: bilby's default `nan`) when the sampler gives none (MCMC).
    pub log_evidence: Option<f64>,
    pub log_evidence_err: Option<f64>,
    /// `ln Z` of the null (no-force) model.
    pub log_noise_evidence: Option<f64>,
    /// `ln Z - ln Z_noise`; computed from the two when `None` and both are known.
    pub log_bayes_factor: Option<f64>,
    pub injection_parameters: Option<BTreeMap<String, f64>>,
    /// Priors by parameter name: the search parameters', and a `DeltaFunction` per fixed one.
    pub priors: BTreeMap<String, Prior>,
    /// Fixed parameters' names (their priors are `DeltaFunction`s).
    pub fixed_parameter_keys: Vec<String>,
    /// Wall time of the sampling, seconds.
    pub sampling_time: Option<f64>,
    /// Free-form: our fit spec, autocorrelation times, ESS, seeds...
    pub meta_data: Map<String, Value>,
    /// Written as `version`; bilby writes e.g. `"bilby=2.8.2"`.
    pub version: String,
}

impl ResultMeta {
    /// Empty metadata for `label`, sampler `sampler`, version `sinfonia=<crate version>`.
    pub fn new(label: &str, sampler: &str) -> Self {
        ResultMeta {
            label: label.into(),
            outdir: ".".into(),
            sampler: sampler.into(),
            log_evidence: None,
            log_evidence_err: None,
            log_noise_evidence: None,
            log_bayes_factor: None,
            injection_parameters: None,
            priors: BTreeMap::new(),
            fixed_parameter_keys: vec![],
            sampling_time: None,
            meta_data: Map::new(),
            version: format!("sinfonia={}", env!("CARGO_PKG_VERSION")),
        }
    }
}

/// A finite number, else `null`.
fn num(x: f64) -> Value {
    serde_json::Number::from_f64(x)
        .map(Value::Number)
        .unwrap_or(Value::Null)
}

/// `post` and `meta` as a bilby result JSON (see the module documentation for the layout).
/// Search parameters are `post.names`, in order; non-finite numbers become `null`.
pub fn result_json(meta: &ResultMeta, post: &Posterior) -> Value {
    let mut out = Map::new();
    out.insert("label".into(), json!(meta.label));
    out.insert("outdir".into(), json!(meta.outdir));
    out.insert("sampler".into(), json!(meta.sampler));
    let bf = meta
        .log_bayes_factor
        .or(match (meta.log_evidence, meta.log_noise_evidence) {
            (Some(z), Some(n)) => Some(z - n),
            _ => None,
        });
    for (k, v) in [
        ("log_evidence", meta.log_evidence),
        ("log_evidence_err", meta.log_evidence_err),
        ("log_noise_evidence", meta.log_noise_evidence),
        ("log_bayes_factor", bf),
    ] {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            out.insert(k.into(), num(v));
        }
    }

    let mut priors = Map::new();
    for (name, p) in &meta.priors {
        priors.insert(name.clone(), p.to_json(name));
    }
    priors.insert("__prior_dict__".into(), json!(true));
    priors.insert("__module__".into(), json!("bilby.core.prior.dict"));
    priors.insert("__name__".into(), json!("PriorDict"));
    out.insert("priors".into(), Value::Object(priors));

    let n = post.samples.len();
    let mut cols = Map::new();
    for (j, name) in post.names.iter().enumerate() {
        let c: Vec<Value> = post
            .samples
            .iter()
            .map(|r| num(r.get(j).copied().unwrap_or(f64::NAN)))
            .collect();
        cols.insert(name.clone(), Value::Array(c));
    }
    for key in &meta.fixed_parameter_keys {
        if cols.contains_key(key) {
            continue;
        }
        if let Some(Prior::DeltaFunction { peak }) = meta.priors.get(key) {
            cols.insert(key.clone(), Value::Array(vec![num(*peak); n]));
        }
    }
    let col = |v: &[f64]| -> Value {
        Value::Array(
            (0..n)
                .map(|i| num(v.get(i).copied().unwrap_or(f64::NAN)))
                .collect(),
        )
    };
    cols.insert("log_likelihood".into(), col(&post.ln_likelihood));
    cols.insert("log_prior".into(), col(&post.ln_prior));
    out.insert(
        "posterior".into(),
        json!({"__dataframe__": true, "content": Value::Object(cols)}),
    );

    out.insert(
        "injection_parameters".into(),
        match &meta.injection_parameters {
            Some(m) => Value::Object(m.iter().map(|(k, v)| (k.clone(), num(*v))).collect()),
            None => Value::Null,
        },
    );
    out.insert("meta_data".into(), Value::Object(meta.meta_data.clone()));
    out.insert("search_parameter_keys".into(), json!(post.names));
    out.insert(
        "fixed_parameter_keys".into(),
        json!(meta.fixed_parameter_keys),
    );
    out.insert("constraint_parameter_keys".into(), json!([]));
    out.insert(
        "sampling_time".into(),
        match meta.sampling_time.filter(|t| t.is_finite()) {
            Some(t) => json!({"__timedelta__": true, "__total_seconds__": t}),
            None => Value::Null,
        },
    );
    out.insert("parameter_labels".into(), json!(post.names));
    out.insert("parameter_labels_with_unit".into(), json!(post.names));
    out.insert("version".into(), json!(meta.version));
    Value::Object(out)
}

/// Checks what bilby needs and writes [`result_json`] to `path` atomically (pretty-printed).
/// Refused: a ragged posterior, non-finite samples, a missing or invalid prior for a search or
/// fixed parameter, a fixed parameter whose prior is not a `DeltaFunction`.
pub fn write_result(path: &Path, meta: &ResultMeta, post: &Posterior) -> Result<()> {
    let bad = |why: String| Error::msg(format!("cannot write {}: {why}", path.display()));
    let d = post.names.len();
    let n = post.samples.len();
    if let Some(i) = post.samples.iter().position(|r| r.len() != d) {
        return Err(bad(format!(
            "sample {i} has {} values for {d} names",
            post.samples[i].len()
        )));
    }
    if post.ln_likelihood.len() != n || post.ln_prior.len() != n {
        return Err(bad(format!(
            "{n} samples but {} log-likelihoods and {} log-priors",
            post.ln_likelihood.len(),
            post.ln_prior.len()
        )));
    }
    if post.samples.iter().flatten().any(|x| !x.is_finite()) {
        return Err(bad("non-finite samples".into()));
    }
    for name in &post.names {
        match meta.priors.get(name) {
            None => return Err(bad(format!("no prior for `{name}`"))),
            Some(p) => p.check().map_err(|e| bad(format!("`{name}`: {e}")))?,
        }
    }
    for name in &meta.fixed_parameter_keys {
        match meta.priors.get(name) {
            Some(p @ Prior::DeltaFunction { .. }) => {
                p.check().map_err(|e| bad(format!("`{name}`: {e}")))?
            }
            _ => {
                return Err(bad(format!(
                    "fixed parameter `{name}` needs a DeltaFunction prior"
                )))
            }
        }
    }
    let v = result_json(meta, post);
    let text = serde_json::to_string_pretty(&v).map_err(|e| bad(e.to_string()))?;
    crate::output::atomic_write(path, text.as_bytes())
}
