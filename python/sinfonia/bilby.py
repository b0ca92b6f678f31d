"""bilby on SINFONIA's likelihood: :class:`DragLikelihood`, a ``bilby.Likelihood``.

    import bilby
    from sinfonia.bilby import DragLikelihood

    lk = DragLikelihood("fits/paper-drag-noise.toml")
    result = bilby.run_sampler(lk, lk.priors(), sampler="dynesty", nlive=50)

``log_likelihood(parameters)`` is :meth:`sinfonia.Likelihood.log_likelihood` at
``parameters`` (bilby 2.8 passes them; without them, ``self.parameters``) (natural units: kappa, p, phi0 in orbital rad, time_scale, eps), the
Gaussian log-likelihood with its normalisation, so bilby's evidences are the same
quantity as ``sinfonia sample``'s. ``noise_log_likelihood()`` (the data without any signal
model) has no meaning for a phase history, whose vacuum is part of the model: it stays
bilby's default, nan. :meth:`DragLikelihood.priors` is the
spec's priors as a ``bilby.core.prior.PriorDict`` (``Uniform``, ``LogUniform``,
``TruncatedGaussian``, ``DeltaFunction``); pass ``fix=`` to pin parameters (a
``DeltaFunction`` prior: bilby then samples the others and still hands the likelihood the
pinned value).
"""

import numpy as np

try:
    import bilby as _bilby
except ImportError as e:  # pragma: no cover - bilby is optional
    raise ImportError(
        "sinfonia.bilby needs bilby: pip install bilby (CI uses bilby==2.8.2)"
    ) from e

from . import Likelihood

__all__ = ["DragLikelihood"]


class DragLikelihood(_bilby.Likelihood):
    """A ``bilby.Likelihood`` over :class:`sinfonia.Likelihood`.

    Parameters
    ----------
    spec : str, os.PathLike, dict or sinfonia.Likelihood
        A likelihood-mode fit spec (``[noise]`` with a known sigma), as a path or a dict of
        its tables, or an already built :class:`sinfonia.Likelihood`.
    data : str or os.PathLike, optional
        A phase history ``t,phase[,sigma]`` replacing the spec's data source.
    """

    def __init__(self, spec, data=None):
        core = spec if isinstance(spec, Likelihood) else Likelihood(spec, data)
        self.core = core
        self.names = list(core.names)
        super().__init__()
        self._x = np.empty(len(self.names))

    def log_likelihood(self, parameters=None):
        """ln L at ``parameters`` (a dict by name; bilby 2.8's calling convention), or at
        ``self.parameters`` where none are given (bilby's older one)."""
        if parameters is None:
            parameters = self._parameters
        x = self._x
        for i, k in enumerate(self.names):
            x[i] = parameters[k]
        return self.core.log_likelihood(x)

    def log_likelihood_ratio(self, parameters=None):
        """``log_likelihood - noise_log_likelihood``: nan (no noise-only model)."""
        return self.log_likelihood(parameters) - self.noise_log_likelihood()

    def priors(self, fix=None):
        """The spec's priors as a ``bilby.core.prior.PriorDict``.

        ``fix``: ``{name: value}`` of parameters to pin (``DeltaFunction`` priors).
        """
        fix = dict(fix or {})
        unknown = set(fix) - set(self.names)
        if unknown:
            raise KeyError(f"not a parameter of this likelihood: {sorted(unknown)}")
        pd = _bilby.core.prior.PriorDict()
        for name, cls, kw in self.core.priors:
            if name in fix:
                pd[name] = _bilby.core.prior.DeltaFunction(peak=float(fix[name]), name=name)
            else:
                pd[name] = getattr(_bilby.core.prior, cls)(name=name, **kw)
        return pd

    def injection_parameters(self):
        """The injection of synthesised data as bilby ``injection_parameters``: kappa and p,
        and the nominal vacuum values (phi0 = 0, time_scale = 1, the system's eps) of the
        sampled vacuum parameters; None for a data file."""
        inj = self.core.injection
        if inj is None:
            return None
        out = {
            "kappa": inj["kappa"],
            "p": inj["p"],
            "phi0": 0.0,
            "time_scale": 1.0,
            "eps": self.core.system["eps"],
        }
        return {k: v for k, v in out.items() if k in self.names}
