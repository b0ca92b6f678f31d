"""SINFONIA from Python: the Rust core's forward models, fits and likelihood.

The functions and classes are the Rust library's own entry points (PyO3), so the numbers
are the command line's to the last bit and the errors carry its messages:

- :func:`simulate` -- the truth (DOP853) of the full force law, as ``sinfonia simulate``
  writes it: a dict of numpy arrays ``t``, ``phase`` and ``sigma`` (None without noise),
  the CSV's ``comment`` line and the ``report`` that ``--json`` prints.
- :func:`fit` -- ``sinfonia fit SPEC [--data FILE]``: the report that ``--json`` writes,
  as a dict (the same keys, the same floats).
- :func:`bench` -- one row of ``sinfonia bench --arm ID --json``.
- :class:`ForwardModel` -- the joint model ``Phi(s t; eps, kappa, p) + phi0`` at any sample
  times, and its exact Jacobian (forward-mode automatic differentiation through the chain).
- :class:`Likelihood` / :func:`likelihood` -- ``ln L`` of a likelihood-mode spec (``[noise]``
  with a known sigma), the target ``sinfonia sample`` samples; :mod:`sinfonia.bilby` wraps
  it as a ``bilby.Likelihood``.
- :class:`SinfoniaError` -- every error of the core (a ``ValueError``); its message is the
  CLI's ``sinfonia: error: MESSAGE`` without the prefix. Warnings that the CLI prints as
  ``sinfonia: warning: ...`` are issued as ``UserWarning``.

Units are the toolkit's (SPEC 1): G = c = M = 1, lengths in r0, times in sqrt(r0^3/M),
orbital phase in rad unless a spec says otherwise. The GIL is released while the core
computes, so threads can run several calls at once.
"""

from ._sinfonia import (  # noqa: F401
    SinfoniaError,
    simulate,
    fit,
    bench,
    ForwardModel,
    Likelihood,
    __version__,
)

__all__ = [
    "SinfoniaError",
    "simulate",
    "fit",
    "bench",
    "ForwardModel",
    "Likelihood",
    "likelihood",
    "__version__",
]


def likelihood(spec, data=None):
    """The likelihood of a likelihood-mode fit spec (a path or a dict of its tables).

    ``data``: a phase history ``t,phase[,sigma]`` (CSV) replacing the spec's data source,
    as ``sinfonia sample --data`` takes it. Returns a :class:`Likelihood`.
    """
    return Likelihood(spec, data)
