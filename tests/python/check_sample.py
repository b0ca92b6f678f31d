"""Check that bilby reads a real `sinfonia sample` result and plots it.

    python check_sample.py RESULT.json OUTDIR

RESULT.json is written by `sinfonia sample tests/fixtures/sample-short.toml --out DIR`.
Checks: bilby.core.result.read_in_result loads it; the posterior has the five sampled
parameters plus log_likelihood and log_prior, no NaN; the injection kappa = 3e-6 lies
within the posterior's 0.5%..99.5% range; bilby's own log-prior of each sample equals the
file's log_prior (to 1e-6); result.plot_corner(filename=...) writes a PNG. Exits 1 with a
message on the first failure.
"""

import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")


def fail(msg):
    print(f"check_sample: FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def main():
    if len(sys.argv) != 3:
        fail("usage: check_sample.py RESULT.json OUTDIR")
    path, outdir = sys.argv[1], sys.argv[2]
    import bilby
    import numpy as np

    bilby.core.utils.logger.setLevel("WARNING")
    try:
        r = bilby.core.result.read_in_result(filename=path)
    except Exception as e:  # noqa: BLE001
        fail(f"read_in_result({path}) raised {type(e).__name__}: {e}")
    names = ["kappa", "p", "phi0", "time_scale", "eps"]
    cols = list(r.posterior.columns)
    for c in names + ["log_likelihood", "log_prior"]:
        if c not in cols:
            fail(f"posterior column {c} missing (have {cols})")
    if r.posterior[names].isnull().values.any():
        fail("NaN in the posterior")
    k = r.posterior["kappa"].values
    lo, hi = np.quantile(k, [0.005, 0.995])
    inj = r.injection_parameters["kappa"]
    if not (lo <= inj <= hi):
        fail(f"injection kappa {inj} outside the posterior's 99% range [{lo}, {hi}]")
    lp = r.priors.ln_prob({n: r.posterior[n].values for n in names}, axis=0)
    d = np.max(np.abs(lp - r.posterior["log_prior"].values))
    if not d < 1e-6:
        fail(f"bilby's log prior differs from the file's by {d}")
    png = os.path.join(outdir, "sample_corner.png")
    r.plot_corner(filename=png)
    if not (os.path.isfile(png) and os.path.getsize(png) > 1000):
        fail(f"plot_corner wrote no PNG at {png}")
    print(f"check_sample: ok ({len(k)} samples, kappa 99% range [{lo:.3e}, {hi:.3e}], log BF {r.log_bayes_factor})")


if __name__ == "__main__":
    main()
