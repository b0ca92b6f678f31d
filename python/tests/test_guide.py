"""The guide's Python page runs (issue 35.3): every ```python block of docs/python.md is
executed in order, in one namespace, from the repository's root, as a reader would paste it.
Where a block's comment gives a value (the fit's verdict), it is checked too."""

import os
import re

import pytest

from conftest import ROOT


def blocks(path):
    text = open(path).read()
    return [(m.start(), m.group(1)) for m in re.finditer(r"```python\n(.*?)```", text, re.S)]


def test_the_python_page_runs(monkeypatch):
    page = os.path.join(ROOT, "docs", "python.md")
    found = blocks(page)
    assert found, "docs/python.md has no ```python block"
    try:
        import bilby  # noqa: F401
    except ImportError:
        pytest.skip("bilby is not installed (the page imports sinfonia.bilby)")
    monkeypatch.chdir(ROOT)
    ns = {}
    for offset, code in found:
        line = open(page).read()[:offset].count("\n") + 2
        try:
            exec(compile(code, f"docs/python.md:{line}", "exec"), ns)
        except Exception as e:  # the page's line in the failure
            raise AssertionError(f"docs/python.md, the block at line {line}: {e!r}") from e
    # the page says what the fit prints
    assert ns["r"]["verdict"] == "in-class"
    assert abs(ns["r"]["kappa"] / 3e-8 - 1) < 1e-3
    assert ns["J"].shape == (500, 5)
