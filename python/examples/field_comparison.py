"""The field's samplers on SINFONIA's likelihood of the paper's noisy injection (issue 32).

    python python/examples/field_comparison.py [--only dynesty500,dynesty,emcee]
        [--dynesty-maxcall N] [--emcee-minutes M] [--json F]

The likelihood and priors are those of ``fits/paper-drag-posterior.toml`` (the noisy
injection of ``paper-drag-noise.toml`` on the auto arm, 5 parameters free with the spec's
priors: kappa log-uniform over [1e-14, 1e-4], p uniform over [-60, 60], phi0 uniform,
time_scale and eps Gaussian), so the numbers compare with ``sinfonia sample
fits/paper-drag-posterior.toml`` (the main job's posterior) one for one. Samplers:

- ``dynesty500``: bilby + dynesty with bilby's default sampling settings (``act-walk``
  with ``naccept = 60``, ``bound = "live"``, ``dlogz = 0.1``) and nlive 500;
- ``dynesty``: the same with bilby's default nlive (1000);
- ``emcee``: emcee's affine-invariant ensemble, 32 walkers started in a ball of 1e-2
  Fisher errors around the joint fit (what a practitioner does with emcee: from the prior
  its walkers would first have to find a peak ~1e-9 of the prior's volume), run in blocks
  of 500 steps until 50 integrated autocorrelation times or ``--emcee-minutes``; burn-in
  2 tau discarded.

A dynesty run that reaches ``--dynesty-maxcall`` likelihood calls stops there (dynesty's
``maxcall``); its ln Z is then the unconverged estimate with the live points added, and the
row says so (``converged`` false, with the calls made). Prints one row per sampler: wall
time, likelihood calls, ln Z (dynesty's, with its error; emcee gives none), ESS, and the
median and 90% interval of each parameter; ``--json`` writes them.
"""

import argparse
import json
import os
import time

try:
    import tomllib
except ImportError:  # Python < 3.11
    import tomli as tomllib

import numpy as np

import sinfonia

HERE = os.path.dirname(os.path.abspath(__file__))
SPEC = os.path.join(HERE, "..", "..", "fits", "paper-drag-posterior.toml")


def quantiles(samples, names):
    out = {}
    for i, k in enumerate(names):
        lo, med, hi = np.quantile(samples[:, i], [0.05, 0.5, 0.95])
        out[k] = {"median": float(med), "q05": float(lo), "q95": float(hi)}
    return out


def run_dynesty(spec, nlive, maxcall, seed):
    import bilby

    from sinfonia.bilby import DragLikelihood

    lk = DragLikelihood(spec)
    priors = lk.priors()
    calls = [0]
    inner = lk.log_likelihood

    def counted(parameters=None):
        calls[0] += 1
        return inner(parameters)

    lk.log_likelihood = counted
    bilby.core.utils.logger.setLevel("WARNING")
    import tempfile

    kw = {} if nlive is None else {"nlive": nlive}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.time()
        res = bilby.run_sampler(
            likelihood=lk,
            priors=priors,
            sampler="dynesty",
            npool=1,
            seed=seed,
            outdir=tmp,
            label="field",
            maxcall=maxcall,
            # bilby's checkpointing loop resets maxcall to its own chunk: without it the
            # cap is dynesty's
            check_point=False,
            save=False,
            clean=True,
            **kw,
        )
        wall = time.time() - t0
    post = res.posterior[lk.names].to_numpy()
    return {
        "sampler": f"bilby {bilby.__version__} + dynesty (defaults"
        + (f", nlive {nlive})" if nlive else ", nlive 1000)"),
        "wall_s": wall,
        "calls": calls[0],
        # dynesty's own count (ours also counts bilby's checks), against its maxcall
        "converged": int(getattr(res, "num_likelihood_evaluations", 0) or 0) < maxcall,
        "ln_z": float(res.log_evidence),
        "ln_z_err": float(res.log_evidence_err),
        "ess": float(len(post)),
        "params": quantiles(post, lk.names),
    }


def run_emcee(spec, minutes, seed):
    import emcee

    core = sinfonia.likelihood(spec)
    names = list(core.names)
    fit = sinfonia.fit(spec)
    x0 = np.array([fit["params"][k] for k in names])
    err = np.array([fit["errors"][k] for k in names])
    rng = np.random.default_rng(seed)
    nw = 32
    p0 = x0 + 1e-2 * err * rng.standard_normal((nw, len(names)))

    def lnpost(x):
        lp = core.log_prior(x)
        if not np.isfinite(lp):
            return -np.inf
        return lp + core.log_likelihood(x)

    s = emcee.EnsembleSampler(nw, len(names), lnpost)
    t0 = time.time()
    state = p0
    tau = np.inf
    while True:
        state = s.run_mcmc(state, 500, progress=False)
        n = s.iteration
        tau = float(np.max(s.get_autocorr_time(quiet=True)))
        if n >= 50 * tau or time.time() - t0 > 60 * minutes:
            break
    wall = time.time() - t0
    burn = int(min(2 * tau, n // 2))
    chain = s.get_chain(discard=burn, flat=True)
    return {
        "sampler": f"emcee {emcee.__version__} (32 walkers, from a ball at the fit)",
        "wall_s": wall,
        "calls": int(nw * n),
        "converged": bool(n >= 50 * tau),
        "steps": int(n),
        "tau": tau,
        "ln_z": None,
        "ln_z_err": None,
        "ess": float(nw * (n - burn) / tau),
        "params": quantiles(chain, names),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default="emcee,dynesty500,dynesty")
    ap.add_argument("--dynesty-maxcall", type=int, default=600_000)
    ap.add_argument("--emcee-minutes", type=float, default=25.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    with open(SPEC, "rb") as f:
        spec = tomllib.load(f)
    rows = []
    for which in a.only.split(","):
        if which == "emcee":
            r = run_emcee(spec, a.emcee_minutes, a.seed)
        elif which == "dynesty500":
            r = run_dynesty(spec, 500, a.dynesty_maxcall, a.seed)
        elif which == "dynesty":
            r = run_dynesty(spec, None, a.dynesty_maxcall, a.seed)
        else:
            raise SystemExit(f"--only: unknown sampler {which!r} (emcee, dynesty500, dynesty)")
        rows.append(r)
        lz = "-" if r["ln_z"] is None else f"{r['ln_z']:.3f} +- {r['ln_z_err']:.3f}"
        print(
            f"{r['sampler']}: {r['wall_s']:.0f} s, {r['calls']} calls, converged {r['converged']}, "
            f"ln Z {lz}, ESS {r['ess']:.0f}",
            flush=True,
        )
        for k, q in r["params"].items():
            print(f"  {k:<10} {q['median']:.6g}  90% [{q['q05']:.6g}, {q['q95']:.6g}]", flush=True)
        if a.json:
            with open(a.json + ".tmp", "w") as f:
                json.dump(rows, f, indent=1)
            os.replace(a.json + ".tmp", a.json)


if __name__ == "__main__":
    main()
