"""Shared fixtures: the repository root and the `sinfonia` CLI binary to compare against.

The binary is $SINFONIA_BIN, else ROOT/target/release/sinfonia (what `cargo build
--release` or `cargo test --release` leaves). Tests that compare with the CLI are skipped
when neither exists, unless $SINFONIA_REQUIRE_CLI is set (CI sets it: a missing binary then
fails).
"""

import os
import subprocess

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def cli():
    exe = os.environ.get("SINFONIA_BIN") or os.path.join(ROOT, "target", "release", "sinfonia")
    if not os.path.isfile(exe):
        if os.environ.get("SINFONIA_REQUIRE_CLI"):
            pytest.fail(f"the sinfonia binary {exe} is missing (cargo build --release)")
        pytest.skip(f"no sinfonia binary at {exe} (cargo build --release)")

    def run(*args, check=True):
        p = subprocess.run(
            [exe, *args], cwd=ROOT, capture_output=True, text=True, timeout=600
        )
        if check and p.returncode != 0:
            raise AssertionError(f"sinfonia {' '.join(args)} failed: {p.stderr}")
        return p

    return run


def cli_error(p):
    """The message of a failed CLI run: stderr's `sinfonia: error: MESSAGE`."""
    assert p.returncode == 1, (p.returncode, p.stderr)
    line = [l for l in p.stderr.splitlines() if l.startswith("sinfonia: error: ")][-1]
    return line[len("sinfonia: error: "):]
