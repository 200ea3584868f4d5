"""The helper process behind :class:`jaxbeam.plot.PendingFigures`: a Python that imports matplotlib and then writes
the figures pickled to it, while the caller goes on (the CLI renders the animation meanwhile, one core each).

A helper needs ~0.4–0.5 s (on a 2-core CPU) to start and import matplotlib before it can write anything. Started
ahead (:func:`start_ahead`, as ``jaxbeam simulate`` does before its rollout) it spends that time while the caller
is still working; :func:`take` then hands over the waiting one. It imports nothing of jaxbeam or JAX, and this
module imports no matplotlib, so a helper can start before the caller's own import of matplotlib.

The helper reads the path of its payload (a pickle: the rcParams to apply, then ``[(figure, path, savefig
kwargs)]``) as one line on its stdin, and exits at once, writing nothing, when stdin closes without one.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import subprocess
import sys

CODE = """
import os, pickle, sys
import matplotlib
line = sys.stdin.buffer.readline()
if not line.endswith(b"\\n"):
    raise SystemExit(0)  # the caller went away or discarded this helper: nothing to write
with open(os.fsdecode(line[:-1]), "rb") as fh:
    with matplotlib.rc_context(pickle.load(fh)):
        for fig, tmp, kwargs in pickle.load(fh):
            fig.savefig(tmp, **kwargs)
"""

_spare: subprocess.Popen | None = None  # a helper started ahead, waiting for its payload


def _spawn() -> subprocess.Popen | None:
    try:
        return subprocess.Popen(
            [sys.executable, "-c", CODE],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,  # a failed helper says nothing: its figures are written by the caller
        )
    except OSError:  # no Python to run: the caller writes the figures itself
        return None


def start_ahead() -> None:
    """Starts a helper now for the next :func:`take` (nothing if one is already waiting)."""
    global _spare
    if _spare is not None and _spare.poll() is None:
        return
    discard()
    _spare = _spawn()


def take() -> subprocess.Popen | None:
    """A helper waiting for its payload: the one started ahead if it is still alive, else a new one; None when
    none can start."""
    global _spare
    helper, _spare = _spare, None
    if helper is None or helper.poll() is not None:
        if helper is not None:
            stop(helper)
        helper = _spawn()
    return helper


def hand(helper: subprocess.Popen, payload: str) -> bool:
    """Gives ``helper`` the path of its payload; False when it cannot be told (it has exited already, or the path
    does not fit on one line): the caller then :func:`stop`-s it and writes the figures itself."""
    line = os.fsencode(payload)
    if b"\n" in line:
        return False
    try:
        helper.stdin.write(line + b"\n")
        helper.stdin.close()
    except (OSError, ValueError):  # a broken pipe: the helper is gone
        return False
    return True


def stop(helper: subprocess.Popen) -> None:
    """Kills ``helper`` (a no-op once it has exited) and reaps it."""
    with contextlib.suppress(OSError):  # closing a broken pipe flushes into it
        helper.stdin.close()
    helper.kill()
    helper.wait()


def discard() -> None:
    """Stops a helper started ahead and never taken (a command that failed before its figures)."""
    global _spare
    helper, _spare = _spare, None
    if helper is not None:
        stop(helper)


atexit.register(discard)
