"""One likelihood evaluation from Python, against the same in Rust (issue 17).

    python python/examples/likelihood_timing.py [SPEC] [N]

Prints ln L at the injection (compare bit for bit with
``cargo run --release --manifest-path python/Cargo.toml --example likelihood_timing``), the
median, minimum and maximum of N (default 21) single calls of ``Likelihood.log_likelihood``
timed one by one (``timeit``), and the call path's own cost: ``log_prior`` takes the same
argument conversion and checks and does no model work, so its time bounds the overhead
that Python adds to every evaluation.
"""

import sys
import timeit

import numpy as np

import sinfonia


def main():
    spec = sys.argv[1] if len(sys.argv) > 1 else "fits/paper-drag-noise.toml"
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 21
    lk = sinfonia.likelihood(spec)
    nominal = {"kappa": 3e-8, "p": 1.0, "phi0": 0.0, "time_scale": 1.0}
    x = np.array([nominal.get(k, 2.5e-6) for k in lk.names])
    print(f"{lk!r} at {x.tolist()}")
    print(f"ln L = {lk.log_likelihood(x)!r}")
    t = sorted(timeit.repeat(lambda: lk.log_likelihood(x), number=1, repeat=n))
    print(
        f"python: one ln L evaluation: median {t[n // 2]:.6f} s, min {t[0]:.6f} s, "
        f"max {t[-1]:.6f} s over {n}"
    )
    m = 20000
    per = min(timeit.repeat(lambda: lk.log_prior(x), number=m, repeat=5)) / m
    print(
        f"python: call path alone (log_prior, same conversion, no model): {per * 1e6:.3f} us "
        f"= {100 * per / t[n // 2]:.4f}% of the median evaluation"
    )


if __name__ == "__main__":
    main()
