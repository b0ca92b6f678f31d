"""bilby + dynesty on the paper's injection through SINFONIA's likelihood (issue 17).

    python python/examples/bilby_paper_injection.py [--nlive 50] [--full] [--outdir DIR]

The data: ``fits/paper-drag-noise.toml`` (kappa = 3e-8, p = 1 over 0.9 t_coal, 76,144
samples one T_isco apart with sigma = 1e-2 rad of white noise, seed 1), read as a dict so
that the example can narrow the drag priors to the paper's region: kappa log-uniform on
[1e-8, 1e-7], p uniform on [0, 2] (the spec's defaults span its fit bounds, 1e-14 .. 1e-4
and -60 .. 60, which a handful of live points compresses only in many more iterations).
By default the vacuum parameters (phi0, time_scale, eps) are pinned at their nominal
values (the spec's ``[vacuum]`` table removed, so that the likelihood is the pinned one)
and dynesty samples (kappa, p); ``--full`` samples all five with the spec's vacuum priors
(a few times longer). The forward model is the auto arm (``model.arm = "auto"``, issue 30):
the ladder's cheapest rung whose model-error budget at this noise shifts no parameter by
0.1 sigma or more. With the vacuum pinned the Fisher errors shrink 40-130x and the spec's
own ``j2-exp@orbit`` would bias kappa by -3.6 sigma (``--arm j2-exp`` shows it: the 90%
intervals miss the injection). Prints the 90% intervals, the
medians, ln Z and the wall time; writes bilby's result into DIR (default: a temporary
folder, removed).
"""

import argparse
import os
import tempfile
import time

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

import bilby

from sinfonia.bilby import DragLikelihood

HERE = os.path.dirname(os.path.abspath(__file__))
SPEC = os.path.join(HERE, "..", "..", "fits", "paper-drag-noise.toml")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--nlive", type=int, default=50)
    ap.add_argument("--full", action="store_true", help="sample the vacuum parameters too")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--outdir", default=None)
    ap.add_argument("--arm", default="auto", help="model.arm (default: the auto arm)")
    a = ap.parse_args()
    with open(SPEC, "rb") as f:
        spec = tomllib.load(f)
    spec["model"]["arm"] = a.arm
    if not a.full:
        del spec["vacuum"]
    spec["prior"] = {
        "kappa": {"dist": "log-uniform", "min": 1e-8, "max": 1e-7},
        "p": {"dist": "uniform", "min": 0.0, "max": 2.0},
    }
    t0 = time.time()
    lk = DragLikelihood(spec)
    inj = lk.injection_parameters()
    priors = lk.priors()
    t_setup = time.time() - t0
    bilby.core.utils.logger.setLevel("WARNING")
    with tempfile.TemporaryDirectory() as tmp:
        t1 = time.time()
        res = bilby.run_sampler(
            likelihood=lk,
            priors=priors,
            sampler="dynesty",
            nlive=a.nlive,
            # uniform draws inside multi-ellipsoid bounds, the bounds from the start (dynesty
            # otherwise draws from the whole cube until its efficiency falls to 10%: the
            # posterior fills ~1e-6 of this prior)
            sample="unif",
            bound="multi",
            first_update={"min_ncall": 2 * a.nlive, "min_eff": 50.0},
            dlogz=0.1,
            npool=1,
            seed=a.seed,
            outdir=a.outdir or tmp,
            label="paper-drag-noise",
            injection_parameters=inj,
            save=bool(a.outdir),
            clean=True,
        )
        wall = time.time() - t1
    post = res.posterior
    print(f"forward model {lk.core.arm}")
    print(
        f"bilby {bilby.__version__} dynesty, nlive {a.nlive}, sampled "
        f"{', '.join(res.search_parameter_keys)}; {len(post)} posterior samples"
    )
    for k in res.search_parameter_keys:
        lo, med, hi = post[k].quantile([0.05, 0.5, 0.95])
        print(
            f"  {k:<10} median {med:.6g}  90% [{lo:.6g}, {hi:.6g}]  injection {inj[k]:.6g}"
            f"  inside: {lo <= inj[k] <= hi}"
        )
    nl = getattr(res, "num_likelihood_evaluations", None)
    print(f"  ln Z = {res.log_evidence:.3f} +- {res.log_evidence_err:.3f}")
    print(
        f"  wall time {wall:.1f} s sampling (+ {t_setup:.1f} s data and truth), "
        f"{nl} likelihood evaluations"
    )


if __name__ == "__main__":
    main()
