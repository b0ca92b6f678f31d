"""sinfonia.bilby.DragLikelihood: bilby's view of our likelihood and priors."""

import os

import numpy as np
import pytest

bilby = pytest.importorskip("bilby")

import sinfonia  # noqa: E402
from sinfonia.bilby import DragLikelihood  # noqa: E402


@pytest.fixture(scope="module")
def dl(root):
    return DragLikelihood(os.path.join(root, "tests", "fixtures", "sample-short.toml"))


def test_log_likelihood_equals_ours(dl):
    assert isinstance(dl, bilby.Likelihood)
    pri = dl.priors()
    samples = pri.sample(20)
    for i in range(20):
        p = {k: samples[k][i] for k in dl.names}
        x = np.array([p[k] for k in dl.names])
        assert dl.log_likelihood(p) == dl.core.log_likelihood(x)
        # bilby's log prior of our priors equals ours
        assert pri.ln_prob(p) == pytest.approx(dl.core.log_prior(x), abs=1e-9)


def test_priors_fix_and_injection(dl):
    inj = dl.injection_parameters()
    assert inj["kappa"] == 3e-6 and inj["p"] == 1.0
    pri = dl.priors(fix={"phi0": 0.0, "time_scale": 1.0, "eps": inj["eps"]})
    assert isinstance(pri["eps"], bilby.core.prior.DeltaFunction)
    assert type(pri["kappa"]).__name__ == "LogUniform"
    with pytest.raises(KeyError):
        dl.priors(fix={"beta": 1.0})
    assert np.isfinite(dl.log_likelihood(inj))
