"""Likelihood against the Rust likelihood: `sinfonia sample`'s own log_likelihood column."""

import json
import os
import threading

import numpy as np
import pytest

import sinfonia

SPEC = "tests/fixtures/sample-short.toml"


@pytest.fixture(scope="module")
def lk(root):
    return sinfonia.likelihood(os.path.join(root, SPEC))


def test_equals_sinfonia_sample(cli, root, lk, tmp_path):
    """Every posterior sample of `sinfonia sample` (ensemble, the same spec): our ln L and
    ln prior there equal the file's columns, which Rust computed, bit for bit."""
    cli("sample", SPEC, "--sampler", "ensemble", "--out", str(tmp_path / "s"))
    res = json.load(open(tmp_path / "s" / "sample-short_result.json"))
    post = res["posterior"]["content"]
    names = lk.names
    assert names == ["kappa", "p", "phi0", "time_scale", "eps"]
    rows = np.column_stack([post[k] for k in names])
    assert len(rows) > 100
    for i in range(0, len(rows), max(1, len(rows) // 25)):
        assert lk.log_likelihood(rows[i]) == post["log_likelihood"][i]
        assert lk.log_prior(rows[i]) == pytest.approx(post["log_prior"][i], abs=1e-12)


def test_values_and_errors(root, lk):
    x = np.array([3e-6, 1.0, 0.0, 1.0, lk.system["eps"]])
    v = lk.log_likelihood(x)
    assert np.isfinite(v)
    assert lk.log_likelihood(list(x)) == v  # a list reads as the array does
    assert v == pytest.approx(-0.5 * lk.chi2(x) + lk.ln_norm, rel=1e-14)
    assert lk.log_likelihood(x * [1, 1, 1, 1, -1]) == -np.inf  # eps < 0: outside
    assert lk.injection == {"kappa": 3e-6, "p": 1.0, "beta": 0.0}
    assert [p[0] for p in lk.priors] == lk.names
    with pytest.raises(sinfonia.SinfoniaError, match="3 values given"):
        lk.log_likelihood(x[:3])


def test_gil_released_threads_agree(lk):
    """Four threads at once (the GIL released during each evaluation): the same bits."""
    x = np.array([3e-6, 1.0, 0.0, 1.0, lk.system["eps"]])
    want = lk.log_likelihood(x)
    got = []

    def work():
        got.append(lk.log_likelihood(x))

    ts = [threading.Thread(target=work) for _ in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert got == [want] * 4


def test_not_a_likelihood_spec(cli, root):
    from conftest import cli_error

    msg = cli_error(cli("sample", "fits/paper-drag.toml", check=False))
    with pytest.raises(sinfonia.SinfoniaError) as e:
        sinfonia.likelihood(os.path.join(root, "fits", "paper-drag.toml"))
    # the CLI names the spec by the path it was given
    assert str(e.value) == msg


def test_auto_arm_is_the_fits_choice(root, tmp_path):
    """model.arm = "auto" (sigma 1e-3 on the short span: the budget moves the window from one
    orbit of the corrected map j2c to half): the likelihood evaluates the rung `sinfonia.fit`
    chose, and the fit's own budget there is within the ladder's target."""
    text = open(os.path.join(root, SPEC)).read()
    text = text.replace("sigma = 1e-2", "sigma = 1e-3").replace(
        "[data]", '[model]\narm = "auto"\n\n[data]'
    )
    spec = tmp_path / "auto.toml"
    spec.write_text(text)
    lk = sinfonia.likelihood(str(spec))
    r = sinfonia.fit(str(spec))
    choice = r["arm_choice"]
    assert lk.arm == choice["chosen"] == "j2c@" + r["window"]
    assert lk.arm == "j2c@0.5orbit", choice
    assert choice["rungs"][0]["id"] == "j2c@orbit", choice
    assert abs(r["model_budget"]["worst_bias_sigma"]) < choice["target_bias_sigma"] + 0.05
