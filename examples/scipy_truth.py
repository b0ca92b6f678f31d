"""Times scipy's solve_ivp(method='DOP853') on the vacuum truth of SPEC 1 (rtol 1e-13,
atol 1e-16, dense output on), for comparison with `cargo run --release --example truth_speed`.
Not a dependency of the crate: `python3 examples/scipy_truth.py`."""
import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

nu, r0 = 0.25, 100.0
eps = nu * r0 ** -2.5
t_end = 0.9 * 5.0 / (256.0 * eps)


def rhs(t, z):
    x, y, vx, vy = z
    r2 = x * x + y * y
    r = math.sqrt(r2)
    ri = 1.0 / r
    v2 = vx * vx + vy * vy
    qv = x * vx + y * vy
    ri2 = ri * ri
    ri3 = ri2 * ri
    ri4 = ri2 * ri2
    ri5 = ri4 * ri
    cv = 3.2 * ri4 - 9.6 * v2 * ri3 + 24.0 * qv * qv * ri5
    cq = qv * (16.0 / 15.0 * ri4 * ri2 + 28.8 * v2 * ri5 - 40.0 * qv * qv * ri5 * ri2)
    k = ri3
    return [vx, vy, eps * (cv * vx + cq * x) - x * k, eps * (cv * vy + cq * y) - y * k]


def kepler_rhs(t, z):
    x, y, vx, vy = z
    k = (x * x + y * y) ** -1.5
    return [vx, vy, -x * k, -y * k]


if __name__ == "__main__":
    rtol = float(sys.argv[1]) if len(sys.argv) > 1 else 1e-13
    z0 = [1.0, 0.0, -64.0 * eps / 5.0, 1.0]
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, t_end), z0, method="DOP853", rtol=rtol, atol=rtol * 1e-3, dense_output=True)
    wall = time.perf_counter() - t0
    phi = np.unwrap(np.arctan2(sol.y[1], sol.y[0]))
    print(f"scipy DOP853 rtol {rtol:.0e}: wall {wall:.3f} s, nfev {sol.nfev}, steps {len(sol.t) - 1}")
    print(f"  phase(t_end) = {phi[-1]:.10f} rad, r = {math.hypot(sol.y[0][-1], sol.y[1][-1]):.8f}")
    # Eccentric Kepler, 100 orbits (cost comparison with tests/integrators.rs).
    z = [1.0, 0.0, 0.0, 1.2]
    a = -0.5 / (0.5 * 1.44 - 1.0)
    T = 2 * math.pi * a ** 1.5
    for rt in (1e-7, 1e-9, 1e-11):
        s = solve_ivp(kepler_rhs, (0.0, 100 * T), z, method="DOP853", rtol=rt, atol=rt * 1e-3)
        print(f"  kepler e=0.44, 100 orbits, rtol {rt:.0e}: nfev {s.nfev}, steps {len(s.t) - 1}")
