"""The import graph of jaxbeam, read with `ast`: no cycle among its modules, no function-local import of a jaxbeam
module (a deferred import hides a cycle; cli.py alone defers for a fast --help), and `import jaxbeam` stays free of
pyplot and of SciPy's interpolate. The checker is itself tested on small synthetic packages, so a red real-package
test means the package."""

import ast
import pathlib
import subprocess
import sys
import textwrap

ROOT = pathlib.Path(__file__).parent.parent
DEFERRING = {"cli"}  # modules allowed to import jaxbeam inside functions


class _Imports(ast.NodeVisitor):
    """Collects (target module, line, inside a function?) for each import of ``package`` in one module."""

    def __init__(self, package, module, submodules):
        self.package, self.module, self.submodules = package, module, submodules
        self.found, self._depth = [], 0

    def _function(self, node):
        self._depth += 1
        self.generic_visit(node)
        self._depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def _add(self, target, node):
        self.found.append((target, node.lineno, self._depth > 0))

    def _resolve(self, dotted):
        """``package`` or ``package.sub`` (deeper names count as their top submodule); None outside the package."""
        parts = dotted.split(".")
        if parts[0] != self.package:
            return None
        return dotted if len(parts) == 1 else f"{self.package}.{parts[1]}"

    def visit_Import(self, node):
        for alias in node.names:
            if (target := self._resolve(alias.name)) is not None:
                self._add(target, node)

    def visit_ImportFrom(self, node):
        if node.level > 1:  # above a flat package
            return
        if node.level:  # relative: from . import x / from .x import y (modules sit directly in the package)
            base = self.package + (f".{node.module}" if node.module else "")
        else:
            base = node.module or ""
        target = self._resolve(base)
        if target is None:
            return
        if target == self.package:  # from package import a, b: submodules are edges to them, other names to __init__
            for alias in node.names:
                self._add(f"{self.package}.{alias.name}" if alias.name in self.submodules else self.package, node)
        else:
            self._add(target, node)


def scan(package_dir):
    """Imports per module of the flat package at ``package_dir``: {module: [(target, line, local)]}."""
    package_dir = pathlib.Path(package_dir)
    package = package_dir.name
    files = sorted(package_dir.glob("*.py"))
    submodules = {p.stem for p in files if p.stem != "__init__"}
    result = {}
    for path in files:
        name = package if path.stem == "__init__" else f"{package}.{path.stem}"
        visitor = _Imports(package, path.stem, submodules)
        visitor.visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
        result[name] = [(t, line, local) for t, line, local in visitor.found if t != name]
    return result


def cycles(imports):
    """The import cycles among module-level imports, each as [a, b, ..., a] (one per strongly connected set)."""
    graph = {m: sorted({t for t, _, local in found if not local and t in imports}) for m, found in imports.items()}
    index, low, stack, on_stack, out, counter = {}, {}, [], set(), [], [0]

    def connect(v):  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(_path_through(graph, set(component)))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def _path_through(graph, component):
    """The shortest cycle through the first module of a strongly connected set (breadth-first), for the message."""
    start = min(component)
    parent, frontier = {}, [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in graph[v]:
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(parent[path[-1]])
                    return [*reversed(path), start]
                if w in component and w not in parent:
                    parent[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"{sorted(component)} is not strongly connected")


def local_imports(imports, deferring=DEFERRING):
    """'module:line imports target' for every function-local import of the package outside ``deferring``."""
    return [
        f"{m}:{line} imports {t} inside a function"
        for m, found in imports.items()
        for t, line, local in found
        if local and m.rsplit(".", 1)[-1] not in deferring
    ]


# --- the checker on synthetic packages -------------------------------------------------------------------------------


def _package(tmp_path, name, files):
    root = tmp_path / name
    root.mkdir()
    for stem, code in files.items():
        (root / f"{stem}.py").write_text(textwrap.dedent(code))
    return root


def test_checker_passes_a_clean_package(tmp_path):
    pkg = _package(
        tmp_path,
        "clean",
        {
            "__init__": "from clean import low\nfrom clean.high import run\n",
            "low": "import math\n",
            "high": "from clean.low import math\nfrom . import low\nimport numpy\n\ndef run():\n    import json\n",
            "cli": "def main():\n    from clean import high\n",  # the one deferring module
        },
    )
    imports = scan(pkg)
    assert cycles(imports) == [] and local_imports(imports) == []
    assert ("clean.low", 1, False) in imports["clean.high"] and ("clean.low", 2, False) in imports["clean.high"]


def test_checker_finds_cycles_through_every_import_form(tmp_path):
    pkg = _package(
        tmp_path,
        "cyc",
        {
            "__init__": "from cyc.a import x\n",
            "a": "from cyc import b\nx = 1\n",  # from package import submodule
            "b": "import cyc.c\n",  # plain import
            "c": "from .a import x\n",  # relative import closes a -> b -> c -> a
            "d": "from cyc import x\n",  # a name from __init__, which imports a ... but nothing imports d
            "e": "class K:\n    from cyc import f\n",  # a class body runs at import time
            "f": "from .e import K\n",  # e <-> f
        },
    )
    found = cycles(scan(pkg))
    assert sorted(found) == [["cyc.a", "cyc.b", "cyc.c", "cyc.a"], ["cyc.e", "cyc.f", "cyc.e"]], found


def test_checker_sees_a_cycle_back_into_the_package_init(tmp_path):
    pkg = _package(tmp_path, "ini", {"__init__": "from ini.a import f\n", "a": "from ini import g\nf = 1\n"})
    assert cycles(scan(pkg)) == [["ini", "ini.a", "ini"]]


def test_checker_finds_function_local_imports_outside_cli(tmp_path):
    pkg = _package(
        tmp_path,
        "loc",
        {
            "__init__": "",
            "a": "def f():\n    from loc import b\n    return b\n",
            "b": "def g():\n    import loc.a\n\nh = lambda: 0\n",
            "c": "async def k():\n    from .a import f\n",
            "cli": "def main():\n    import loc.a\n",
        },
    )
    imports = scan(pkg)
    assert local_imports(imports) == [
        "loc.a:2 imports loc.b inside a function",
        "loc.b:2 imports loc.a inside a function",
        "loc.c:2 imports loc.a inside a function",
    ]
    assert cycles(imports) == []  # deferred imports are not module-level edges (a <-> b only inside functions)


# --- the real package ------------------------------------------------------------------------------------------------


def test_jaxbeam_modules_import_without_cycles():
    found = cycles(scan(ROOT / "jaxbeam"))
    assert not found, "import cycles: " + "; ".join(" -> ".join(c) for c in found)


def test_jaxbeam_has_no_function_local_imports_outside_cli():
    found = local_imports(scan(ROOT / "jaxbeam"))
    assert not found, "\n".join(found)


def _printed(code: str) -> str:
    """What ``code`` prints in a fresh interpreter (where nothing is imported yet)."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip()


def test_import_jaxbeam_imports_matplotlib_only_when_jb_plot_is_used():
    """... and never scipy.interpolate (about 1 s of every import when _spline used SciPy's BSpline)."""
    code = (
        "import sys, jaxbeam as jb; before = 'matplotlib' in sys.modules or 'scipy.interpolate' in sys.modules; "
        "fig, ax = jb.plot.speed("
        "type('T', (), {'t': [0.0, 1.0], 'speed': [0.0, 0.2]})()); "
        "print(before, 'matplotlib' in sys.modules, 'matplotlib.pyplot' in sys.modules, type(fig).__name__)"
    )
    assert _printed(code) == "False True False Figure"


def test_import_jaxbeam_imports_the_optimisers_only_when_jb_optimize_is_used():
    """optax and CasADi (~0.16 s) wait for ``jb.optimize``; ``from jaxbeam import optimize`` is the same module, and
    ``dir(jb)`` lists both deferred modules before their first use."""
    code = (
        "import sys, jaxbeam as jb; solvers = ('optax', 'casadi', 'jaxbeam.optimize'); "
        "before = [m in sys.modules for m in solvers]; listed = {'optimize', 'plot'} <= set(dir(jb)); "
        "from jaxbeam import optimize; "
        "print(before, listed, [m in sys.modules for m in solvers], optimize is jb.optimize, "
        "jb.optimize.time_optimal.__name__)"
    )
    assert _printed(code) == "[False, False, False] True [True, True, True] True time_optimal"
