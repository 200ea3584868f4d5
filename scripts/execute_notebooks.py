"""Executes the notebooks under notebooks/ and writes each back in place with its outputs, so they read on GitHub
without running.

    python scripts/execute_notebooks.py              # every notebook, small mode (the committed outputs)
    python scripts/execute_notebooks.py --full       # today's full sizes (minutes; for a local look)
    python scripts/execute_notebooks.py notebooks/02_paper_scenario.ipynb

The size reaches each notebook's first code cell through the environment variable ``JAXBEAM_NOTEBOOK_SIZE``
(``small`` or ``full``; unset means full). Figures are drawn at 72 dpi (a matplotlibrc given to the kernel) so the
committed files stay small; per-cell timings and other volatile metadata are not recorded, so a re-run changes
only what the notebook computes. Errors are never allowed: a failing cell stops the run and nothing is written.
tests/test_notebooks.py executes the notebooks through :func:`execute` as well.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pathlib
import sys
import tempfile
import time

import nbformat
from nbclient import NotebookClient

ROOT = pathlib.Path(__file__).resolve().parent.parent
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
SIZE_VARIABLE = "JAXBEAM_NOTEBOOK_SIZE"
SIZES = ("small", "full")
FIGURE_DPI = 72


@contextlib.contextmanager
def _kernel_environment(size: str):
    """Sets the size and a matplotlibrc with a small figure dpi for the kernel (it inherits os.environ)."""
    with tempfile.TemporaryDirectory() as tmp:
        rc = pathlib.Path(tmp) / "matplotlibrc"
        rc.write_text(f"figure.dpi: {FIGURE_DPI}\n")
        new = {SIZE_VARIABLE: size, "MATPLOTLIBRC": str(rc)}
        old = {k: os.environ.get(k) for k in new}
        os.environ.update(new)
        try:
            yield
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def execute(path, *, size: str = "small", timeout: int = 600, cwd=None):
    """Runs the notebook at ``path`` top to bottom in a fresh python3 kernel and returns it with its outputs.

    Args:
        path: the .ipynb file (not modified). size: ``"small"`` or ``"full"``, given to the notebook as
            ``JAXBEAM_NOTEBOOK_SIZE``. timeout: seconds allowed per cell. cwd: the kernel's working directory
            (default: the notebook's folder).

    Raises:
        nbclient.exceptions.CellExecutionError: a cell raised (errors are never allowed).
    """
    if size not in SIZES:
        raise ValueError(f"size={size!r} must be one of {SIZES}")
    path = pathlib.Path(path)
    book = nbformat.read(path, as_version=4)
    client = NotebookClient(
        book,
        timeout=timeout,
        kernel_name="python3",
        allow_errors=False,
        record_timing=False,
        resources={"metadata": {"path": str(cwd or path.parent)}},
    )
    with _kernel_environment(size):
        client.execute()
    return book


def _clean(book):
    """Drops volatile metadata (timings, widget state) so that a re-run only changes what the notebook computes."""
    for cell in book.cells:
        cell.metadata.pop("execution", None)
    book.metadata.pop("widgets", None)
    return book


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("notebooks", nargs="*", type=pathlib.Path, help="default: every notebook under notebooks/")
    parser.add_argument("--full", action="store_true", help="full sizes instead of the small mode")
    parser.add_argument("--timeout", type=int, default=600, help="seconds per cell (default 600)")
    args = parser.parse_args(argv)
    size = "full" if args.full else "small"
    for path in args.notebooks or NOTEBOOKS:
        start = time.perf_counter()
        book = _clean(execute(path, size=size, timeout=args.timeout))
        nbformat.validate(book)
        nbformat.write(book, path)
        print(f"{path.name}: {size}, {time.perf_counter() - start:.1f} s, {path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
