"""The README's examples run as written, and every picture it shows exists in the repository."""

import pathlib
import re
import warnings

import numpy as np
import pytest

import jaxbeam as jb

ROOT = pathlib.Path(__file__).parent.parent
README = (ROOT / "README.md").read_text()


def test_readme_opens_with_the_two_commands():
    block = re.search(r"```bash\n(.*?)```", README, re.S).group(1).strip().splitlines()
    assert block[0].endswith("jaxbeam simulate --out out/") and block[1].endswith("python -m pytest")
    assert block[1] in (ROOT / ".ci" / "run").read_text()


def test_readme_example_runs():
    code = re.search(r"## Ten lines of API\n\n```python\n(.*?)```", README, re.S).group(1)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - the documented example
    assert namespace["res"].status == "converged"
    assert float(namespace["emu"].max_drift) < 1e-4


def test_floor_plan_to_commands_example_runs(tmp_path, monkeypatch):
    """The README's "from floor plan to commands" block, as written (in a temporary directory): the profile holds
    every limit, the commands file is written, and the held commands' drift is the half period of travel."""
    code = re.search(r"## From floor plan to commands\n\n.*?```python\n(.*?)```", README, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error", jb.LimitWarning)  # simulate(limits=) must find nothing to report
        exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - the documented example
    res, cmd, lim = namespace["res"], namespace["cmd"], namespace["lim"]
    assert res.status == "converged" and res.limits_hold
    assert float(np.max(namespace["traj"].speed)) == pytest.approx(lim.max_speed, rel=1e-3)  # the cap binds
    header = (tmp_path / "commands_10hz.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["t_s", "robot1_v_m_s", "robot1_omega_rad_s"]
    assert 0.5 * lim.max_speed * 0.1 * 0.8 < cmd.zoh_drift < 0.5 * lim.max_speed * 0.1 * 1.2


def test_space_example_runs(tmp_path, monkeypatch):
    """The README's corridor block, as written: a clearance for the formation and one per design of the grid
    (tests/test_batch.py checks the sweep's against jb.clearance), and the envelope figure is written."""
    code = re.search(r"## Space: bodies, corridors, clearance\n\n.*?```python\n(.*?)```", README, re.S).group(1)
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - the documented example
    c, gaps = namespace["c"], np.asarray(namespace["gaps"])
    assert 0 < float(c.min) < 0.45 and gaps.shape == (6,)
    assert (tmp_path / "envelope.png").stat().st_size > 0


def test_every_picture_in_the_readme_exists():
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", README)
    assert pictures
    for rel in pictures:
        assert (ROOT / rel).is_file() and (ROOT / rel).stat().st_size > 0, rel
