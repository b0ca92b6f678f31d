//! `sinfonia._sinfonia`: the SINFONIA core as a Python extension module (PyO3, abi3).
//!
//! Thin bindings over the library's own entry points, so that Python sees the same numbers
//! and the same messages as the command line:
//! - [`simulate`]: `sinfonia::cli::simulate::simulate` (the rows of `sinfonia simulate`);
//! - [`fit`]: `sinfonia::cli::fit::fit_quiet` (the report of `sinfonia fit --json`);
//! - [`bench`]: `sinfonia::cli::bench::one_row` (one row of `sinfonia bench --json`);
//! - [`ForwardModel`]: the joint model's phase `Phi(s t; eps, kappa, p) + phi0` at given
//!   times and its exact Jacobian (forward-mode AD, `Joint::jacobian`);
//! - [`Likelihood`]: `ln L` of a likelihood-mode spec (`JointTarget`, the target that
//!   `sinfonia sample` samples).
//!
//! Every library error becomes `sinfonia.SinfoniaError` (a `ValueError`) whose message is
//! the CLI's `sinfonia: error: MESSAGE` text without the prefix; a panic, which would be a
//! bug, becomes one too. Computations run with the GIL released (`py.allow_threads`).
//! Arrays out are vectors handed to numpy without a copy; arrays in are read in place
//! when they are contiguous float64.

use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use sinfonia::cli::simulate::{PhaseArg, SimulateArgs, Units};
use sinfonia::error::Error;
use sinfonia::inference::analysis::noisy;
use sinfonia::inference::analysis::prepare::Prepared;
use sinfonia::inference::config::plan::FitPlan;
use sinfonia::inference::model::forward::Forward;
use sinfonia::inference::model::likelihood::{Joint, Param, Samples, NP};
use sinfonia::inference::sampling::posterior::JointTarget;
use sinfonia::inference::sampling::Target;
use std::ffi::CString;
use std::path::{Path, PathBuf};

pyo3::create_exception!(
    sinfonia,
    SinfoniaError,
    PyValueError,
    "An error of the SINFONIA core. Its message is the command line's (`sinfonia: error: MESSAGE` without the prefix)."
);

fn py_err(e: Error) -> PyErr {
    SinfoniaError::new_err(e.to_string())
}

/// Run `f` with the GIL released; a library error or a panic becomes a `SinfoniaError`.
fn nogil<T: Send, F>(py: Python<'_>, f: F) -> PyResult<T>
where
    F: FnOnce() -> Result<T, Error> + Send,
{
    py.allow_threads(|| {
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|p| {
            let what = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown".into());
            Err(Error::msg(format!(
                "internal error (a panic, please report it): {what}"
            )))
        })
    })
    .map_err(py_err)
}

/// Issue Python `UserWarning`s (what the CLI prints as `sinfonia: warning: ...`).
fn warn_all(py: Python<'_>, warnings: &[String]) -> PyResult<()> {
    let cat = py.get_type::<pyo3::exceptions::PyUserWarning>();
    for w in warnings {
        let msg = CString::new(w.replace('\0', " ")).unwrap_or_default();
        PyErr::warn(py, &cat, &msg, 2)?;
    }
    Ok(())
}

/// A JSON text as Python objects (`json.loads`: floats round-trip exactly).
fn json_to_py<'py>(py: Python<'py>, s: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (s,))
}

fn to_json<T: serde::Serialize>(v: &T) -> Result<String, Error> {
    serde_json::to_string(v).map_err(|e| Error::msg(e.to_string()))
}

/// A spec given as a path (read as `sinfonia fit PATH` reads it; relative data files
/// against its folder) or as a dict (the TOML's tables as dicts; relative files against
/// the working directory; named `<dict>` in messages).
fn load_plan(py: Python<'_>, spec: &Bound<'_, PyAny>) -> PyResult<(FitPlan, PathBuf)> {
    if spec.is_instance_of::<PyDict>() {
        let text: String = py
            .import("json")?
            .call_method1("dumps", (spec,))?
            .extract()?;
        let plan = nogil(py, move || {
            let v: toml::Value = serde_json::from_str(&text)
                .map_err(|e| Error::msg(format!("<dict>: not a fit spec: {e}")))?;
            let toml_text = toml::to_string(&v)
                .map_err(|e| Error::msg(format!("<dict>: not a fit spec: {e}")))?;
            FitPlan::parse(&toml_text, "<dict>")
        })?;
        Ok((plan, PathBuf::from(".")))
    } else {
        let path: PathBuf = spec.extract().map_err(|_| {
            pyo3::exceptions::PyTypeError::new_err(
                "spec: a path to a fit spec (TOML) or a dict of its tables",
            )
        })?;
        let dir = sinfonia::cli::fit::spec_dir(&path);
        let plan = nogil(py, || FitPlan::read(&path))?;
        Ok((plan, dir))
    }
}

/// A float vector from a numpy array (read in place when contiguous float64) or a sequence.
fn read_vec(x: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if let Ok(a) = x.downcast::<PyArray1<f64>>() {
        let r = a.readonly();
        if let Ok(s) = r.as_slice() {
            return Ok(s.to_vec());
        }
        return Ok(r.as_array().to_vec());
    }
    x.extract::<Vec<f64>>()
}

/// The truth (DOP853) of the full force law, as `sinfonia simulate` writes it: `t`, `phase`,
/// `sigma` (arrays), `comment` (the CSV's `#` line) and `report` (what `--json` prints).
#[pyfunction]
#[pyo3(signature = (*, nu=0.25, r0=None, kappa=None, p=None, beta=None, frac=0.9, rtol=1e-14,
    dt=None, units="code", mass=None, f_gw0=None, phase=None, noise=None, seed=None,
    a_los=None, force=None))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    nu: f64,
    r0: Option<f64>,
    kappa: Option<f64>,
    p: Option<f64>,
    beta: Option<f64>,
    frac: f64,
    rtol: f64,
    dt: Option<f64>,
    units: &str,
    mass: Option<f64>,
    f_gw0: Option<f64>,
    phase: Option<&str>,
    noise: Option<f64>,
    seed: Option<u64>,
    a_los: Option<f64>,
    force: Option<String>,
) -> PyResult<Bound<'py, PyDict>> {
    let units = match units {
        "code" => Units::Code,
        "physical" => Units::Physical,
        u => {
            return Err(SinfoniaError::new_err(format!(
                "invalid value '{u}' for units [possible values: code, physical]"
            )))
        }
    };
    let phase = match phase {
        None => None,
        Some("orbital") => Some(PhaseArg::Orbital),
        Some("gw") => Some(PhaseArg::Gw),
        Some(x) => {
            return Err(SinfoniaError::new_err(format!(
                "invalid value '{x}' for phase [possible values: orbital, gw]"
            )))
        }
    };
    if let (Some(_), Some(_)) = (r0, f_gw0) {
        return Err(SinfoniaError::new_err(
            "the argument r0 cannot be used with f_gw0 (r0 follows from f_gw0 and the mass)",
        ));
    }
    let a = SimulateArgs {
        nu,
        r0: r0.unwrap_or(100.0),
        kappa,
        p,
        beta,
        a_los,
        force,
        frac,
        rtol,
        dt,
        units,
        mass,
        f_gw0,
        phase,
        noise,
        seed,
        out: None,
        json: false,
    };
    let (s, report) = nogil(py, move || {
        let s = sinfonia::cli::simulate::simulate(&a)?;
        let report = to_json(&s.report)?;
        Ok((s, report))
    })?;
    let d = PyDict::new(py);
    d.set_item("report", json_to_py(py, &report)?)?;
    d.set_item("t", s.t.into_pyarray(py))?;
    d.set_item("phase", s.phase.into_pyarray(py))?;
    match s.sigma {
        Some(v) => d.set_item("sigma", v.into_pyarray(py))?,
        None => d.set_item("sigma", py.None())?,
    }
    d.set_item("comment", s.comment)?;
    Ok(d)
}

/// Fit a spec as `sinfonia fit SPEC [--data FILE]` does; the report as `--json` writes it.
#[pyfunction]
#[pyo3(signature = (spec, data=None))]
fn fit<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    data: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let (plan, dir) = load_plan(py, spec)?;
    let (json, warnings) = nogil(py, || {
        let (r, w) = sinfonia::cli::fit::fit_quiet(&plan, &dir, data.as_deref())?;
        Ok((to_json(&r)?, w))
    })?;
    warn_all(py, &warnings)?;
    json_to_py(py, &json)
}

/// One row of `sinfonia bench --arm ID --rtol R --frac F --json`.
#[pyfunction]
#[pyo3(name = "bench", signature = (arm, rtol=1e-14, frac=0.9))]
fn bench_row<'py>(py: Python<'py>, arm: &str, rtol: f64, frac: f64) -> PyResult<Bound<'py, PyAny>> {
    let id = arm.to_string();
    let json = nogil(py, move || {
        let row = sinfonia::cli::bench::one_row(&id, rtol, frac)?;
        to_json(&row)
    })?;
    json_to_py(py, &json)
}

/// The joint parameters in natural units from 2 (kappa, p), 5 (.., phi0, time_scale, eps)
/// or 6 (.., accel) values, and how many were given beyond (kappa, p) up to the vacuum's
/// five (the Jacobian's columns: 5, or 6 with accel); missing vacuum ones take their
/// nominal values (phi0 = 0, time_scale = 1, eps = the system's, accel = 0).
fn natural_params(params: &[f64], eps: f64) -> Result<([f64; NP], usize), Error> {
    match params.len() {
        2 => Ok(([params[0], params[1], 0.0, 1.0, eps, 0.0], 5)),
        5 => Ok(([params[0], params[1], params[2], params[3], params[4], 0.0], 5)),
        6 => Ok((
            [params[0], params[1], params[2], params[3], params[4], params[5]],
            6,
        )),
        n => Err(Error::msg(format!(
            "params: (kappa, p), (kappa, p, phi0, time_scale, eps) or (kappa, p, phi0, time_scale, eps, accel), not {n} values"
        ))),
    }
}

/// The forward model of a fit spec (or of an arm, window and system).
#[pyclass(frozen, module = "sinfonia")]
struct ForwardModel {
    fwd: Forward,
    label: String,
}

impl ForwardModel {
    fn from_plan(plan: &FitPlan) -> Result<ForwardModel, Error> {
        Ok(ForwardModel {
            fwd: sinfonia::inference::analysis::prepare::forward_model(plan, plan.t_end)?,
            label: format!(
                "{}@{} (trial rate: {})",
                plan.arm_label(),
                plan.spec.model.window,
                plan.entry.name()
            ),
        })
    }

    /// The joint model over `times` at natural parameters `x`, with its Jacobian (natural
    /// units) when `jac`.
    fn eval(
        &self,
        times: Vec<f64>,
        (x, cols): ([f64; NP], usize),
        jac: bool,
    ) -> Result<(Vec<f64>, Option<Vec<Vec<f64>>>), Error> {
        let n = times.len();
        if n == 0 {
            return Err(Error::msg("times: no sample times"));
        }
        if let Some(i) = times.windows(2).position(|w| !(w[1] >= w[0])) {
            return Err(Error::msg(format!(
                "times: not ascending at index {} ({} after {})",
                i + 1,
                times[i + 1],
                times[i]
            )));
        }
        if !(times[0] >= 0.0) {
            return Err(Error::domain(
                "times[0]",
                times[0],
                "must be >= 0 (t = 0 at z0)",
            ));
        }
        for (k, name) in Param::NAMES.iter().enumerate() {
            if !x[k].is_finite() {
                return Err(Error::domain(name, x[k], "must be finite"));
            }
        }
        if x[0] < 0.0 {
            return Err(Error::domain("kappa", x[0], "a drag strength must be >= 0"));
        }
        for p in [Param::LnTimeScale, Param::LnEps] {
            let k = p.index();
            if !(x[k] > 0.0) {
                return Err(Error::domain(p.name(), x[k], "must be > 0"));
            }
        }
        let drag = x[0] > 0.0;
        if jac && !drag {
            return Err(Error::domain(
                "kappa",
                x[0],
                "the Jacobian is taken in ln kappa: kappa must be > 0",
            ));
        }
        let samples = Samples {
            phase: vec![0.0; n],
            noise: std::sync::Arc::new(sinfonia::inference::data::noise::white::White::known(
                1.0, n,
            )),
            t: times,
        };
        let mut base = [0.0; NP];
        for (k, p) in Param::ALL.iter().enumerate() {
            base[k] = if k == 0 && !drag {
                0.0
            } else {
                p.internal(x[k])
            };
        }
        let joint = Joint::raw(
            &self.fwd,
            &samples,
            vec![0.0; n],
            drag,
            if jac {
                Param::ALL[..cols].to_vec()
            } else {
                Vec::new()
            },
            base,
            [[f64::NEG_INFINITY, f64::INFINITY]; NP],
        );
        if !jac {
            return Ok((joint.model::<f64>(&base, n)?, None));
        }
        let (m, j) = joint.jacobian(&base[..cols], n)?;
        // internal (ln kappa, p, phi0, ln s, ln eps) to natural: d/dv = d/dln v / v
        let scale: Vec<f64> = Param::ALL[..cols]
            .iter()
            .enumerate()
            .map(|(k, p)| if p.is_log() { 1.0 / x[k] } else { 1.0 })
            .collect();
        let j = j
            .into_iter()
            .map(|row| row.iter().zip(&scale).map(|(a, b)| a * b).collect())
            .collect();
        Ok((m, Some(j)))
    }
}

#[pymethods]
impl ForwardModel {
    /// ForwardModel(arm="j2-exp", window="orbit", *, nu=0.25, r0=100.0, frac=0.9, entry=None)
    #[new]
    #[pyo3(signature = (arm="j2-exp", window="orbit", *, nu=0.25, r0=100.0, frac=0.9, entry=None))]
    fn new(
        py: Python<'_>,
        arm: &str,
        window: &str,
        nu: f64,
        r0: f64,
        frac: f64,
        entry: Option<&str>,
    ) -> PyResult<Self> {
        let mut system = toml::Table::new();
        system.insert("nu".into(), nu.into());
        system.insert("r0".into(), r0.into());
        system.insert("frac".into(), frac.into());
        let mut model = toml::Table::new();
        model.insert("arm".into(), arm.into());
        model.insert("window".into(), window.into());
        if let Some(e) = entry {
            model.insert("entry".into(), e.into());
        }
        let mut data = toml::Table::new();
        data.insert("source".into(), "truth".into());
        let mut spec = toml::Table::new();
        spec.insert("name".into(), "forward-model".into());
        spec.insert("data".into(), data.into());
        spec.insert("system".into(), system.into());
        spec.insert("model".into(), model.into());
        nogil(py, move || {
            let text = toml::to_string(&spec).map_err(|e| Error::msg(e.to_string()))?;
            let plan = FitPlan::parse(&text, "ForwardModel")?;
            ForwardModel::from_plan(&plan)
        })
    }

    /// ForwardModel.from_spec(spec): the forward model of a fit spec (path or dict).
    #[staticmethod]
    fn from_spec(py: Python<'_>, spec: &Bound<'_, PyAny>) -> PyResult<Self> {
        let (plan, _) = load_plan(py, spec)?;
        nogil(py, || ForwardModel::from_plan(&plan))
    }

    /// The model's orbital phase (rad) at `times` (code units, ascending, from t >= 0).
    #[pyo3(signature = (times, params))]
    fn phase<'py>(
        &self,
        py: Python<'py>,
        times: PyReadonlyArray1<'py, f64>,
        params: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = times.as_array().to_vec();
        let x = natural_params(&read_vec(params)?, self.fwd.sys.eps).map_err(py_err)?;
        let (m, _) = nogil(py, || self.eval(t, x, false))?;
        Ok(m.into_pyarray(py))
    }

    /// (phase, J): the phase at `times` and its Jacobian J[i, k] = d phase_i / d param_k over
    /// (kappa, p, phi0, time_scale, eps[, accel]: with six params) in natural units, exact
    /// (forward-mode AD).
    #[pyo3(signature = (times, params))]
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        times: PyReadonlyArray1<'py, f64>,
        params: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>)> {
        let t = times.as_array().to_vec();
        let x = natural_params(&read_vec(params)?, self.fwd.sys.eps).map_err(py_err)?;
        let (m, j) = nogil(py, || self.eval(t, x, true))?;
        let j = j.unwrap_or_default();
        let arr = PyArray2::from_vec2(py, &j).map_err(|e| SinfoniaError::new_err(e.to_string()))?;
        Ok((m.into_pyarray(py), arr))
    }

    /// The system's nominal vacuum parameters and span.
    #[getter]
    fn system<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = to_json(&self.fwd.sys).map_err(py_err)?;
        let d = json_to_py(py, &s)?;
        d.set_item("t_end", self.fwd.t_end)?;
        Ok(d)
    }

    /// The end of the spec's span (code units).
    #[getter]
    fn t_end(&self) -> f64 {
        self.fwd.t_end
    }

    fn __repr__(&self) -> String {
        format!(
            "ForwardModel({}, nu = {}, r0 = {}, t_end = {})",
            self.label, self.fwd.sys.nu, self.fwd.sys.r0, self.fwd.t_end
        )
    }
}

self_cell::self_cell!(
    /// The prepared data and samples, and the target that borrows them.
    struct TargetCell {
        owner: (Prepared, Samples),
        #[covariant]
        dependent: JointTarget,
    }
);

/// `ln L` of a likelihood-mode spec, over its sampled parameters in natural units.
#[pyclass(frozen, module = "sinfonia")]
struct Likelihood {
    cell: TargetCell,
    names: Vec<String>,
    /// (name, bilby class, keyword arguments) of each sampled parameter's prior.
    priors: Vec<(String, String, Vec<(String, f64)>)>,
    injection: Option<String>,
    spec_name: String,
    system: String,
    /// The forward model evaluated, `arm@window` (with `model.arm = "auto"`: the ladder's
    /// choice at the spec's own data, as `sinfonia fit` and `sinfonia sample` make it).
    arm: String,
}

impl Likelihood {
    fn target(&self) -> &JointTarget<'_> {
        self.cell.borrow_dependent()
    }

    fn point(&self, x: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
        let v = read_vec(x)?;
        let d = self.target().dim();
        if v.len() != d {
            return Err(SinfoniaError::new_err(format!(
                "{}: {} values given, the likelihood has {d} parameters ({})",
                self.spec_name,
                v.len(),
                self.names.join(", ")
            )));
        }
        Ok(v)
    }
}

#[pymethods]
impl Likelihood {
    /// Likelihood(spec, data=None): the spec's data prepared (synthesised or read, as
    /// `sinfonia sample` does), its sampled parameters and their priors.
    #[new]
    #[pyo3(signature = (spec, data=None))]
    fn new(py: Python<'_>, spec: &Bound<'_, PyAny>, data: Option<PathBuf>) -> PyResult<Self> {
        let (plan, dir) = load_plan(py, spec)?;
        let (lk, warnings) = nogil(py, || build_likelihood(&plan, &dir, data.as_deref()))?;
        warn_all(py, &warnings)?;
        Ok(lk)
    }

    /// ln L at `x` (natural units, in the order of `names`): the Gaussian log-likelihood
    /// with its normalisation, -inf where the model fails (as `sinfonia sample`).
    fn log_likelihood(&self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let v = self.point(x)?;
        nogil(py, || Ok(self.target().ln_likelihood(&v)))
    }

    /// ln prior at `x` (natural units): the spec's priors, normalised.
    fn log_prior(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let v = self.point(x)?;
        Ok(self.target().ln_prior(&v))
    }

    /// The prior transform of a point `u` of the unit cube (each coordinate's inverse CDF).
    fn prior_transform<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = self.point(u)?;
        Ok(self.target().from_unit(&v).into_pyarray(py))
    }

    /// chi^2 of the data at `x` (natural units).
    fn chi2(&self, py: Python<'_>, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let v = self.point(x)?;
        let t = self.target();
        let xi = t.internal(&v);
        nogil(py, || t.joint.chi2(&xi, t.joint.n()))
    }

    /// The forward model evaluated, `arm@window` (`model.arm = "auto"`: the window the
    /// model-error budget chose; see the README).
    #[getter]
    fn arm(&self) -> String {
        self.arm.clone()
    }

    /// The sampled parameters' names (natural units; phi0 in orbital rad).
    #[getter]
    fn names(&self) -> Vec<String> {
        self.names.clone()
    }

    /// Each sampled parameter's prior as (name, bilby class name, keyword arguments).
    #[getter]
    fn priors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let out = PyList::empty(py);
        for (n, cls, kw) in &self.priors {
            let d = PyDict::new(py);
            for (k, v) in kw {
                d.set_item(k, v)?;
            }
            out.append((n, cls, d))?;
        }
        Ok(out)
    }

    /// The injection of synthesised data ({kappa, p, beta}), None for a data file.
    #[getter]
    fn injection<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        match &self.injection {
            Some(s) => json_to_py(py, s),
            None => Ok(py.None().into_bound(py)),
        }
    }

    /// The spec's system (nu, r0, eps, t_coal, t_isco, r_isco; code units).
    #[getter]
    fn system<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.system)
    }

    /// Number of data samples.
    #[getter]
    fn n_samples(&self) -> usize {
        self.target().joint.n()
    }

    /// `-sum ln(sqrt(2 pi) sigma_i)`, the normalisation inside `log_likelihood`.
    #[getter]
    fn ln_norm(&self) -> f64 {
        self.target().ln_norm
    }

    fn __repr__(&self) -> String {
        format!(
            "Likelihood({}: {} samples; parameters {})",
            self.spec_name,
            self.target().joint.n(),
            self.names.join(", ")
        )
    }
}

/// The target `sinfonia sample` samples, but with the spec's values (not a fit's optimum)
/// for the parameters it does not sample.
fn build_likelihood(
    plan: &FitPlan,
    dir: &Path,
    data: Option<&Path>,
) -> Result<(Likelihood, Vec<String>), Error> {
    // `sinfonia sample`'s check first (its message)
    let priors = plan.priors()?;
    let lp = plan
        .likelihood
        .ok_or_else(|| Error::msg("no likelihood mode"))?;
    let fixed = plan.fixed_by_prior();
    let (prep, warnings) = sinfonia::cli::fit::prepare_quiet(plan, dir, data)?;
    let samples = noisy::samples(&prep.data, &lp, plan.t_end)?;
    // model.arm = "auto": the ladder's choice on the data (a pilot fit and the rungs'
    // budgets), the forward model `sinfonia sample` would sample on
    let prep = if plan.auto_arm {
        let (_, chosen) = sinfonia::inference::analysis::auto_arm::fit_prepared(
            plan,
            &prep,
            &lp,
            &samples,
            &|_| {},
        )?;
        chosen.unwrap_or(prep)
    } else {
        prep
    };
    let arm = sinfonia::inference::analysis::auto_arm::model_id(plan, &prep);
    let injection = match prep.injection {
        Some(i) => Some(to_json(&i)?),
        None => None,
    };
    let cell = TargetCell::try_new((prep, samples), |(prep, samples)| {
        let j = noisy::joint_model(plan, prep, &lp, samples)?;
        let mut base = j.base;
        for (k, v) in fixed.iter().enumerate() {
            if let Some(v) = v {
                base[k] = Param::ALL[k].internal(*v);
            }
        }
        Ok::<_, Error>(JointTarget::new(
            &j.with(true, j.free.clone(), base),
            &priors,
        ))
    })?;
    let t = cell.borrow_dependent();
    let names = t.names();
    let pr = names
        .iter()
        .zip(&t.priors)
        .map(|(n, p)| {
            let b = sinfonia::inference::report::bilby::Prior::from(p);
            (
                n.clone(),
                b.class_name().to_string(),
                b.kwargs()
                    .into_iter()
                    .map(|(k, v)| (k.to_string(), v))
                    .collect(),
            )
        })
        .collect();
    Ok((
        Likelihood {
            names,
            priors: pr,
            injection,
            spec_name: plan.name().to_string(),
            system: to_json(&plan.sys)?,
            cell,
            arm,
        },
        warnings,
    ))
}

/// The extension module.
#[pymodule]
fn _sinfonia(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SinfoniaError", m.py().get_type::<SinfoniaError>())?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(bench_row, m)?)?;
    m.add_class::<ForwardModel>()?;
    m.add_class::<Likelihood>()?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
