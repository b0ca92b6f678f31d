"""Check that bilby reads SINFONIA's result JSON (src/inference/report/bilby.rs) and plots it.

    python check_bilby.py RESULT.json OUTDIR

RESULT.json is written by `cargo run --release --example bilby_fixture -- RESULT.json`: 2,000
draws of a correlated 3-D Gaussian in (kappa, p, time_scale) plus a fixed eps = 0. Checks:
bilby.core.result.read_in_result loads it; the posterior has the three parameters,
log_likelihood and log_prior (and eps), 2,000 rows, no NaN; the sample means and standard
deviations match the fixture's (meta_data) within 5 standard errors / 10 %; the correlations
within 0.1; log_evidence, log_evidence_err, log_noise_evidence, log_bayes_factor;
injection_parameters; the priors' types and arguments; sampling_time; and
result.plot_corner(filename=...) writes a PNG. Exits 1 with a message on the first failure.
"""

import math
import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")


def fail(msg):
    print(f"check_bilby: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def check(cond, msg):
    if not cond:
        fail(msg)


def main():
    if len(sys.argv) != 3:
        fail("usage: check_bilby.py RESULT.json OUTDIR")
    path, outdir = sys.argv[1], sys.argv[2]
    import bilby
    import numpy as np

    bilby.core.utils.logger.setLevel("WARNING")
    try:
        res = bilby.core.result.read_in_result(filename=path)
    except Exception as e:  # noqa: BLE001 - report any load failure
        fail(f"read_in_result({path!r}) raised {type(e).__name__}: {e}")

    names = ["kappa", "p", "time_scale"]
    post = res.posterior
    cols = list(post.columns)
    for c in names + ["log_likelihood", "log_prior", "eps"]:
        check(c in cols, f"posterior lacks column {c!r} (has {cols})")
    check(len(post) == 2000, f"posterior has {len(post)} rows, expected 2000")
    check(not post.isnull().values.any(), "posterior holds NaN/null")
    check(res.search_parameter_keys == names, f"search_parameter_keys {res.search_parameter_keys}")
    check(res.fixed_parameter_keys == ["eps"], f"fixed_parameter_keys {res.fixed_parameter_keys}")
    check((post["eps"] == 0.0).all(), "fixed eps column is not 0")
    check((post["log_likelihood"] <= 0).all(), "log_likelihood > 0 in the fixture")

    md = res.meta_data
    mean, sd, corr = (np.array(md[k], float) for k in ("fixture_mean", "fixture_sd", "fixture_corr"))
    x = post[names].to_numpy()
    n = len(x)
    m_hat, s_hat = x.mean(axis=0), x.std(axis=0, ddof=1)
    for k, name in enumerate(names):
        se = sd[k] / math.sqrt(n)
        check(abs(m_hat[k] - mean[k]) < 5 * se,
              f"mean of {name} {m_hat[k]:.6e} vs {mean[k]:.6e}: more than 5 standard errors ({se:.2e})")
        check(abs(s_hat[k] / sd[k] - 1) < 0.1, f"sd of {name} {s_hat[k]:.3e} vs {sd[k]:.3e}: off by > 10%")
    c_hat = np.corrcoef(x.T)
    check(np.abs(c_hat - corr).max() < 0.1, f"correlations {c_hat.round(3).tolist()} vs {corr.tolist()}")

    def close(a, b, what):
        check(a is not None and math.isfinite(a) and abs(a - b) < 1e-12, f"{what} = {a!r}, expected {b}")

    close(res.log_evidence, -12.345, "log_evidence")
    close(res.log_evidence_err, 0.067, "log_evidence_err")
    close(res.log_noise_evidence, -20.5, "log_noise_evidence")
    close(res.log_bayes_factor, 8.155, "log_bayes_factor")
    inj = res.injection_parameters
    check(isinstance(inj, dict), f"injection_parameters is {type(inj).__name__}")
    for name, v in zip(names + ["eps"], list(mean) + [0.0]):
        check(name in inj and abs(inj[name] - v) <= 1e-15 * max(1.0, abs(v)),
              f"injection_parameters[{name!r}] = {inj.get(name)!r}, expected {v}")

    pri = res.priors
    P = bilby.core.prior
    check(isinstance(pri, P.PriorDict), f"priors is {type(pri).__name__}, not a PriorDict")
    want = {
        "kappa": (P.LogUniform, dict(minimum=1e-9, maximum=1e-6)),
        "p": (P.Uniform, dict(minimum=0.0, maximum=3.0)),
        "time_scale": (P.TruncatedGaussian, dict(mu=1.0, sigma=1e-6, minimum=1 - 1e-5, maximum=1 + 1e-5)),
        "eps": (P.DeltaFunction, dict(peak=0.0)),
    }
    for name, (cls, kw) in want.items():
        check(name in pri, f"no prior for {name!r}")
        check(type(pri[name]) is cls, f"prior {name!r} is {type(pri[name]).__name__}, expected {cls.__name__}")
        for k, v in kw.items():
            got = getattr(pri[name], k)
            check(abs(got - v) <= 1e-15 * max(1.0, abs(v)), f"prior {name!r}.{k} = {got}, expected {v}")
    # the fixture's samples lie in the priors' support, and bilby's ln-prior matches ours
    lp = np.array([pri.ln_prob({k: row[i] for i, k in enumerate(names)}) for row in x[:50]])
    check(np.all(np.isfinite(lp)), "samples outside bilby's prior support")
    check(np.allclose(lp, post["log_prior"].to_numpy()[:50], rtol=1e-9, atol=1e-6),
          "bilby's ln prior differs from the file's log_prior")
    st = res.sampling_time
    secs = st.total_seconds() if hasattr(st, "total_seconds") else st
    check(secs == 1.5, f"sampling_time {st!r}")
    check(res.sampler == "sinfonia-fixture", f"sampler {res.sampler!r}")

    png = os.path.join(outdir, "bilby_corner.png")
    if os.path.exists(png):
        os.remove(png)
    try:
        res.plot_corner(filename=png, truths=True)
    except Exception as e:  # noqa: BLE001
        fail(f"plot_corner raised {type(e).__name__}: {e}")
    check(os.path.isfile(png) and os.path.getsize(png) > 10_000, f"plot_corner wrote no PNG at {png}")
    with open(png, "rb") as f:
        check(f.read(8) == b"\x89PNG\r\n\x1a\n", f"{png} is not a PNG")
    print(f"check_bilby: OK: bilby {bilby.__version__} read {path} ({n} samples of {names}), "
          f"ln Z = {res.log_evidence} +- {res.log_evidence_err}, corner plot {png}")


if __name__ == "__main__":
    main()
