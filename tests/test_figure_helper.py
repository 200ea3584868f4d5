"""The figures' helper process: started ahead it is taken by the next figures, a dead one is replaced, one never
taken is stopped, and a payload it cannot be told about is refused (the caller then writes the figures)."""

import pickle

import pytest
from matplotlib.figure import Figure

from jaxbeam import _figure_helper


@pytest.fixture(autouse=True)
def _no_spare_left():
    yield
    _figure_helper.discard()
    assert _figure_helper._spare is None


def _payload(tmp_path, name="fig.png"):
    fig = Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1], [1, 0])
    out = tmp_path / name
    payload = tmp_path / "payload.pickle"
    with open(payload, "wb") as fh:
        pickle.dump({"lines.linewidth": 3.0}, fh)
        pickle.dump([(fig, str(out), {"dpi": 20, "format": "png"})], fh)
    return payload, out


def test_a_helper_started_ahead_is_taken_once_and_writes_its_payload(tmp_path):
    _figure_helper.start_ahead()
    spare = _figure_helper._spare
    _figure_helper.start_ahead()  # one is waiting already: nothing new
    assert _figure_helper._spare is spare
    helper = _figure_helper.take()
    assert helper is spare and _figure_helper._spare is None
    payload, out = _payload(tmp_path)
    assert _figure_helper.hand(helper, str(payload))
    assert helper.wait(timeout=60) == 0
    assert out.read_bytes().startswith(b"\x89PNG")
    fresh = _figure_helper.take()  # none waiting: a new one
    assert fresh is not None and fresh is not spare
    _figure_helper.stop(fresh)
    assert fresh.returncode is not None


def test_a_dead_spare_is_replaced_and_one_never_taken_is_stopped(tmp_path, monkeypatch):
    monkeypatch.setattr(_figure_helper, "CODE", "raise SystemExit(5)")
    _figure_helper.start_ahead()
    dead = _figure_helper._spare
    dead.wait(timeout=60)
    monkeypatch.undo()
    _figure_helper.start_ahead()  # the dead one is reaped and replaced
    alive = _figure_helper._spare
    assert alive is not dead and dead.stdin.closed and alive.poll() is None
    _figure_helper.discard()
    assert _figure_helper._spare is None and alive.returncode is not None and alive.stdin.closed


def test_a_payload_it_cannot_be_told_about_is_refused(tmp_path):
    helper = _figure_helper.take()
    assert not _figure_helper.hand(helper, str(tmp_path / "two\nlines.pickle"))
    _figure_helper.stop(helper)
    gone = _figure_helper.take()
    _figure_helper.stop(gone)
    assert not _figure_helper.hand(gone, str(tmp_path / "payload.pickle"))  # its stdin is closed: refused


def test_a_helper_told_nothing_exits_cleanly_and_writes_nothing(tmp_path):
    helper = _figure_helper.take()
    helper.stdin.close()
    assert helper.wait(timeout=60) == 0
    assert list(tmp_path.iterdir()) == []
