"""ForwardModel: the phase and its exact (forward-mode AD) Jacobian."""

import numpy as np
import pytest

import sinfonia


@pytest.fixture(scope="module")
def fm():
    return sinfonia.ForwardModel("j2-exp", "orbit", nu=0.25, r0=100.0, frac=0.9)


def test_phase_shape_and_start(fm):
    t = np.linspace(0.0, 0.99 * fm.t_end, 300)
    ph = fm.phase(t, [3e-8, 1.0])
    assert ph.shape == t.shape and ph.dtype == np.float64
    assert ph[0] == 0.0 and np.all(np.diff(ph) > 0)
    # phi0 is an offset; the vacuum (kappa = 0) trails the drag by the injection's ~9 rad
    assert np.array_equal(fm.phase(t, [3e-8, 1.0, 0.5, 1.0, fm.system["eps"]]), ph + 0.5)
    dephasing = ph[-1] - fm.phase(t, [0.0, 1.0])[-1]
    assert 8.0 < dephasing < 10.0
    # the same inputs, the same bits
    assert np.array_equal(fm.phase(t, [3e-8, 1.0]), ph)


def test_jacobian_matches_central_differences(fm):
    """J[:, k] against (phase(x + h_k e_k) - phase(x - h_k e_k)) / 2 h_k over the whole span.

    A central difference errs by h^2 |phi'''| / 6 (truncation) plus ~1e-16 |phi| / h
    (rounding; |phi| reaches 9,500 rad); the steps below sit near the optimum of each
    parameter (measured: the difference then agrees with J to 2.5e-10 .. 1.9e-7 of the
    column's largest entry; 10x smaller or larger steps give 1e-9 .. 2.5e-5, rounding- or
    truncation-limited). Tolerance 2e-6: ten times the worst measured agreement, and far
    below a wrong derivative (a window's worth of error is ~1e-3).
    """
    eps = fm.system["eps"]
    t = np.linspace(0.0, 0.99 * fm.t_end, 400)
    x0 = np.array([3e-8, 1.0, 0.1, 1.0, eps])
    ph, jac = fm.jacobian(t, x0)
    assert jac.shape == (t.size, 5)
    # the dual-number pass rounds its values differently from the plain f64 pass (ulps)
    np.testing.assert_allclose(ph, fm.phase(t, x0), rtol=1e-13, atol=0)
    steps = np.array([3e-11, 1e-3, 1e-3, 1e-7, eps * 1e-6])
    for k, h in enumerate(steps):
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        fd = (fm.phase(t, xp) - fm.phase(t, xm)) / (2 * h)
        err = np.max(np.abs(fd - jac[:, k])) / np.max(np.abs(jac[:, k]))
        assert err < 2e-6, (k, err)
    np.testing.assert_array_equal(jac[:, 2], 1.0)  # d phase / d phi0


def test_from_spec_and_errors(root):
    import os

    fm = sinfonia.ForwardModel.from_spec(os.path.join(root, "fits", "paper-drag.toml"))
    assert "j2-exp@orbit" in repr(fm)
    t = np.linspace(0.0, 100.0, 10)
    with pytest.raises(sinfonia.SinfoniaError, match="not ascending"):
        fm.phase(t[::-1].copy(), [3e-8, 1.0])
    with pytest.raises(sinfonia.SinfoniaError, match="kappa must be > 0"):
        fm.jacobian(t, [0.0, 1.0])
    with pytest.raises(sinfonia.SinfoniaError, match="not 3 values"):
        fm.phase(t, [3e-8, 1.0, 0.0])
    with pytest.raises(sinfonia.SinfoniaError, match="arm"):
        sinfonia.ForwardModel("no-such-arm")
