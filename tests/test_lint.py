"""The code, tests, benchmarks, notebooks and scripts pass ruff (configured in pyproject.toml)."""

import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).parent.parent


@pytest.mark.skipif(
    shutil.which("ruff") is None
    and subprocess.run([sys.executable, "-m", "ruff", "--version"], capture_output=True).returncode != 0,
    reason="ruff not installed",
)
def test_ruff_check():
    out = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "jaxbeam", "tests", "benchmarks", "notebooks", "scripts"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stdout[-3000:]
