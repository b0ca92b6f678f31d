"""simulate() against `sinfonia simulate`: the same rows, bit for bit, and the same report."""

import json

import numpy as np
import pytest

import sinfonia


def read_csv(path):
    rows = [l for l in open(path).read().splitlines() if not l.startswith("#")]
    header = rows[0].split(",")
    cols = list(zip(*[[float(v) for v in r.split(",")] for r in rows[1:]]))
    return header, [np.array(c) for c in cols]


def test_shapes_and_dtype():
    s = sinfonia.simulate(kappa=3e-8, p=1.0, frac=0.05)
    assert s["t"].dtype == np.float64 and s["phase"].dtype == np.float64
    assert s["t"].shape == s["phase"].shape == (s["report"]["rows"],)
    assert s["sigma"] is None and s["comment"] == ""
    assert s["t"][0] == 0.0 and s["phase"][0] == 0.0
    assert np.all(np.diff(s["t"]) > 0) and np.all(np.diff(s["phase"]) > 0)
    assert s["t"][-1] == s["report"]["t_end"]


@pytest.mark.parametrize(
    "kw, args",
    [
        (dict(kappa=3e-8, p=1.0, frac=0.1), ["--kappa", "3e-8", "--p", "1", "--frac", "0.1"]),
        (
            dict(frac=0.1, noise=0.02, seed=7, units="physical", mass=2.8),
            ["--frac", "0.1", "--noise", "0.02", "--seed", "7", "--units", "physical",
             "--mass", "2.8"],
        ),
        (dict(frac=0.05, a_los=-5e-8), ["--frac", "0.05", "--a-los", "-5e-8"]),
        (
            dict(frac=0.05, force="kind=ostriker,A=9e-6,alpha=1,c_s=10,ln_lambda=3"),
            ["--frac", "0.05", "--force", "kind=ostriker,A=9e-6,alpha=1,c_s=10,ln_lambda=3"],
        ),
    ],
)
def test_rows_equal_the_cli_csv(cli, tmp_path, kw, args):
    out = tmp_path / "h.csv"
    cli("simulate", *args, "--out", str(out))
    rep = json.loads(cli("simulate", *args, "--json").stdout)
    s = sinfonia.simulate(**kw)
    header, cols = read_csv(out)
    assert header == (["t", "phase", "sigma"] if "noise" in kw else ["t", "phase"])
    # shortest round-trip floats in the CSV: parsing them gives the very same doubles
    assert np.array_equal(s["t"], cols[0])
    assert np.array_equal(s["phase"], cols[1])
    if "noise" in kw:
        assert np.array_equal(s["sigma"], cols[2])
        assert open(out).readline() == s["comment"]
    for k, v in rep.items():
        if k not in ("wall_s", "out"):
            assert s["report"][k] == v, k


def test_errors_carry_the_cli_message(cli):
    from conftest import cli_error

    for kw, args in [
        (dict(frac=2.0), ["--frac", "2"]),
        (dict(kappa=-1.0, p=1.0), ["--kappa", "-1", "--p", "1"]),
        (dict(units="physical"), ["--units", "physical"]),
        (dict(nu=0.3), ["--nu", "0.3"]),
        (dict(force="kind=ostriker,c_s=0"), ["--force", "kind=ostriker,c_s=0"]),
    ]:
        msg = cli_error(cli("simulate", *args, "--json", check=False))
        with pytest.raises(sinfonia.SinfoniaError) as e:
            sinfonia.simulate(**kw)
        assert str(e.value) == msg
        assert isinstance(e.value, ValueError)
