"""fit() against `sinfonia fit --json`: every field equal (the wall times aside)."""

import json
import os

import pytest

import sinfonia

TIMES = {"wall_s", "wall_truth_s"}


def assert_same(a, b, path="report"):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            if k not in TIMES:
                assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    else:
        assert a == b, f"{path}: python {a!r}, cli {b!r}"


def test_paper_injection_equals_the_cli(cli, root, tmp_path):
    """The paper's injection (fits/paper-drag.toml): the same kappa, p, residuals, floors,
    verdict, per-start results and evaluation counts, bit for bit (~15 s each)."""
    out = tmp_path / "cli.json"
    p = cli("fit", "fits/paper-drag.toml", "--json", str(out))
    want = json.load(open(out))
    got = sinfonia.fit(os.path.join(root, "fits", "paper-drag.toml"))
    assert_same(got, want)
    # and the printed digits: `kappa = 2.999118e-8   p = 1.001427`
    line = [l for l in p.stdout.splitlines() if l.strip().startswith("kappa =")][0]
    assert f"kappa = {got['kappa']:.6e}".replace("e-08", "e-8") in line
    assert f"p = {got['p']:.6f}" in line
    assert got["verdict"] == "in-class"


def test_dict_spec_equals_the_file(cli, root, tmp_path):
    """A spec as a dict (the TOML's tables) fits as its file does (the vacuum null: decided
    before any fit, a few seconds)."""
    try:
        import tomllib
    except ImportError:  # pragma: no cover
        pytest.skip("tomllib needs Python 3.11")
    path = os.path.join(root, "fits", "vacuum-null.toml")
    spec = tomllib.load(open(path, "rb"))
    out = tmp_path / "cli.json"
    cli("fit", "fits/vacuum-null.toml", "--json", str(out))
    want = json.load(open(out))
    got = sinfonia.fit(spec)
    want["spec"] = got["spec"]  # the source's name: <dict> against the path
    assert_same(got, want)
    assert got["verdict"] == "null"


def test_fit_errors_carry_the_cli_message(cli, root, tmp_path):
    from conftest import cli_error

    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n[data]\nsource = "truth"\nkapa = 1e-8\n')
    for args in [[str(bad)], ["no-such-spec.toml"], ["fits/paper-drag.toml", "--data", "no.csv"]]:
        msg = cli_error(cli("fit", *args, check=False))
        spec, data = args[0], (args[2] if len(args) > 2 else None)
        if not os.path.isabs(spec):
            # the CLI ran in the repository root; so do the relative paths here
            cwd = os.getcwd()
            os.chdir(root)
        else:
            cwd = None
        try:
            with pytest.raises(sinfonia.SinfoniaError) as e:
                sinfonia.fit(spec, data=data)
        finally:
            if cwd:
                os.chdir(cwd)
        assert str(e.value) == msg


def test_bench_row_equals_the_cli(cli, tmp_path):
    out = tmp_path / "b.json"
    cli("bench", "--arm", "j2-exp@orbit", "--frac", "0.2", "--json", str(out))
    want = json.load(open(out))[0]
    got = sinfonia.bench("j2-exp@orbit", frac=0.2)
    for k in ("arm", "window", "windows", "dphi_rad", "trk", "exponent", "nfev", "truth_limited", "lost"):
        assert got[k] == want[k], k
    with pytest.raises(sinfonia.SinfoniaError, match="invalid frac"):
        sinfonia.bench("j2-exp@orbit", frac=1.5)
