"""Type stubs of sinfonia (the PyO3 extension sinfonia._sinfonia, re-exported)."""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

Spec = Union[str, "os.PathLike[str]", Dict[str, Any]]
Params = Union[Sequence[float], npt.NDArray[np.float64]]

class SinfoniaError(ValueError):
    """An error of the core; the message is the CLI's (`sinfonia: error: MESSAGE`)."""

def simulate(
    *,
    nu: float = 0.25,
    r0: Optional[float] = None,
    kappa: Optional[float] = None,
    p: Optional[float] = None,
    beta: Optional[float] = None,
    frac: float = 0.9,
    rtol: float = 1e-14,
    dt: Optional[float] = None,
    units: str = "code",
    mass: Optional[float] = None,
    f_gw0: Optional[float] = None,
    phase: Optional[str] = None,
    noise: Optional[float] = None,
    seed: Optional[int] = None,
    a_los: Optional[float] = None,
    force: Optional[str] = None,
) -> Dict[str, Any]:
    """`sinfonia simulate`: `t`, `phase` (float64 arrays, the CSV's rows in its units and
    phase), `sigma` (array with `noise`, else None), `comment` (the CSV's `#` line) and
    `report` (what `--json` prints). r0 defaults to 100 M (or follows from f_gw0). `a_los`
    is `--a-los` (the line-of-sight acceleration, 1 / T_u), `force` is `--force`'s
    `KEY=VALUE,...` (an environment force, e.g. "kind=eddington,rate=3e-8")."""

def fit(spec: Spec, data: Optional[Union[str, "os.PathLike[str]"]] = None) -> Dict[str, Any]:
    """`sinfonia fit SPEC [--data FILE]`: the report `--json` writes (same keys, same floats)."""

def bench(arm: str, rtol: float = 1e-14, frac: float = 0.9) -> Dict[str, Any]:
    """One row of `sinfonia bench --arm ARM --rtol RTOL --frac FRAC --json`."""

def likelihood(spec: Spec, data: Optional[Union[str, "os.PathLike[str]"]] = None) -> "Likelihood":
    """The Likelihood of a likelihood-mode spec."""

class ForwardModel:
    """The joint model `Phi(s t; eps, kappa, p) + phi0` of a forward-model arm."""

    def __init__(
        self,
        arm: str = "j2-exp",
        window: str = "orbit",
        *,
        nu: float = 0.25,
        r0: float = 100.0,
        frac: float = 0.9,
        entry: Optional[str] = None,
    ) -> None: ...
    @staticmethod
    def from_spec(spec: Spec) -> "ForwardModel": ...
    def phase(self, times: npt.NDArray[np.float64], params: Params) -> npt.NDArray[np.float64]:
        """Orbital phase (rad) at ascending code-unit `times`; params (kappa, p) or
        (kappa, p, phi0, time_scale, eps); kappa = 0: the vacuum."""
    def jacobian(
        self, times: npt.NDArray[np.float64], params: Params
    ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(phase, J), J[i, k] = d phase_i / d (kappa, p, phi0, time_scale, eps)_k, exact."""
    @property
    def system(self) -> Dict[str, float]: ...
    @property
    def t_end(self) -> float: ...

class Likelihood:
    """ln L of a likelihood-mode spec over its sampled parameters (natural units)."""

    def __init__(self, spec: Spec, data: Optional[Union[str, "os.PathLike[str]"]] = None) -> None: ...
    def log_likelihood(self, x: Params) -> float: ...
    def log_prior(self, x: Params) -> float: ...
    def prior_transform(self, u: Params) -> npt.NDArray[np.float64]: ...
    def chi2(self, x: Params) -> float: ...
    @property
    def names(self) -> List[str]: ...
    @property
    def priors(self) -> List[Tuple[str, str, Dict[str, float]]]: ...
    @property
    def injection(self) -> Optional[Dict[str, float]]: ...
    @property
    def system(self) -> Dict[str, float]: ...
    @property
    def n_samples(self) -> int: ...
    @property
    def ln_norm(self) -> float: ...
    @property
    def arm(self) -> str: ...
