"""Every notebook under notebooks/ runs to the end in small mode without error (marker: notebook), through the
same code path as scripts/execute_notebooks.py, which stores their outputs."""

import importlib.util
import pathlib

import nbformat
import pytest

ROOT = pathlib.Path(__file__).parent.parent
_spec = importlib.util.spec_from_file_location("execute_notebooks", ROOT / "scripts" / "execute_notebooks.py")
execute_notebooks = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(execute_notebooks)
NOTEBOOKS = execute_notebooks.NOTEBOOKS


def problems(book):
    """What shows that a notebook did not run through: code cells never executed, error outputs, a wrong size."""
    found = []
    code = [c for c in book.cells if c.cell_type == "code"]
    for i, cell in enumerate(code):
        if cell.get("execution_count") is None:
            found.append(f"code cell {i} did not run")
        for out in cell.get("outputs", []):
            if out.output_type == "error":
                found.append(f"code cell {i} raised {out.ename}: {out.evalue}")
    first = "".join(o.get("text", "") for o in code[0].get("outputs", []) if o.output_type == "stream")
    if "notebook size: small" not in first:
        found.append(f"the first code cell did not report small mode (printed {first!r})")
    return found


@pytest.mark.notebook
@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, tmp_path):
    book = execute_notebooks.execute(path, size="small", timeout=300, cwd=tmp_path)  # raises on a failing cell
    assert problems(book) == []


def test_problems_sees_skipped_cells_errors_and_the_wrong_size():
    """The check itself, on a notebook as a run with allow_errors=True, or one cut short, leaves it."""
    ran = nbformat.v4.new_code_cell("print('notebook size: small')", execution_count=1)
    ran.outputs = [nbformat.v4.new_output("stream", name="stdout", text="notebook size: small\n")]
    failed = nbformat.v4.new_code_cell("1 / 0", execution_count=2)
    failed.outputs = [nbformat.v4.new_output("error", ename="ZeroDivisionError", evalue="division by zero")]
    never = nbformat.v4.new_code_cell("print('after')")
    book = nbformat.v4.new_notebook(cells=[ran, failed, never])
    assert problems(book) == ["code cell 1 raised ZeroDivisionError: division by zero", "code cell 2 did not run"]
    ran.outputs[0].text = "notebook size: full\n"
    assert problems(nbformat.v4.new_notebook(cells=[ran]))[0].startswith("the first code cell did not report small")


def test_there_are_six_notebooks():
    assert [p.stem[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05", "06"]
