"""The project's boundaries, read from its source with ``ast`` (nothing is imported or run).

The import graph has one node per module under ``icesim/``, ``estimator/``, ``experiments/`` and
``benchmarks/`` and one edge per import statement, wherever it stands (module level or inside a
function), relative imports resolved against the importing module's package. ``from p import m``
where ``p.m`` is a module is an edge to ``p.m``; ``from p import name`` an edge to ``p``. A lazy package
face (PEP 562) names its submodules as strings for ``importlib.import_module``: in an ``__init__.py``,
a string constant that is a project module's name is an edge too, as is ``import_module("a.b")``.

Asserted:
1. no import cycles between the project's modules (each reported as a path a → b → a; imports under
   ``if TYPE_CHECKING:`` never run and are left out of this one);
2. no module imports another module's ``_private`` name (``from m import _x``, ``m._x`` on an imported
   module, or a ``_private`` module from outside its package; ``__future__`` and dunder names excluded);
3. ``icesim`` imports from ``estimator`` only the survey contract ``estimator.io`` (and its submodules),
   ``estimator.errors``, ``estimator.frames``, ``estimator.commandline`` and ``estimator.lazy``;
4. ``estimator`` imports nothing from ``icesim`` or ``experiments``;
5. no module (of those packages, or of ``tests/``) is over 500 lines.

Each failure names the module, the line and the imported name. The last tests build the graph of a
small synthetic package in a temporary folder, to show that each check finds what it should.
"""

from __future__ import annotations

import ast
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("icesim", "estimator", "experiments", "benchmarks")
MAX_LINES = 500
ICESIM_MAY_IMPORT = ("estimator.io", "estimator.errors", "estimator.frames", "estimator.commandline",
                     "estimator.lazy")


# ---- the graph ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Import:
    """One import of ``target`` (a project module, or an outside one) by ``source`` at ``line``:
    ``name`` is the attribute taken from it (None for the module itself); ``runtime`` is False under
    ``if TYPE_CHECKING:``."""

    source: str
    line: int
    target: str
    name: str | None
    runtime: bool = True

    def where(self) -> str:
        what = self.target if self.name is None else f"{self.target}.{self.name}"
        return f"{self.source} (line {self.line}) imports {what}"


def discover(root: Path, packages: tuple[str, ...]) -> dict[str, Path]:
    """Every module of ``packages`` under ``root``: dotted name → file (``p/__init__.py`` is ``p``)."""
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _package_of(module: str, path: Path) -> str:
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _resolve_from(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module named by ``from ... import`` in ``module``."""
    if not node.level:
        return node.module or ""
    base = _package_of(module, path).split(".")
    if node.level - 1 > len(base) - 1 and node.level > 1:
        raise ValueError(f"{module} (line {node.lineno}): relative import beyond the top-level package")
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def module_imports(module: str, path: Path, modules: dict[str, Path]) -> tuple[list[Import], list[Import]]:
    """(the imports of one module, its uses ``m._x`` of an imported module's private attributes)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    runtime_of: dict[int, bool] = {}

    def mark(node: ast.AST, runtime: bool) -> None:
        for child in ast.iter_child_nodes(node):
            here = runtime
            if isinstance(node, ast.If) and _is_type_checking(node.test) and child in node.body:
                here = False
            runtime_of[id(child)] = here
            mark(child, here)

    mark(tree, True)
    imports: list[Import] = []
    bound: dict[str, str] = {}          # local name → the module it is bound to
    for node in ast.walk(tree):
        runtime = runtime_of.get(id(node), True)
        if isinstance(node, ast.Import):
            for alias in node.names:
                imports.append(Import(module, node.lineno, alias.name, None, runtime))
                if alias.asname:
                    bound[alias.asname] = alias.name
                else:
                    top = alias.name.split(".")[0]
                    bound[top] = top
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_from(module, path, node)
            if base == "__future__":
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in modules:
                    imports.append(Import(module, node.lineno, sub, None, runtime))
                    bound[alias.asname or alias.name] = sub
                else:
                    imports.append(Import(module, node.lineno, base, alias.name, runtime))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if name in ("import_module", "__import__") and node.args[0].value in modules:
                imports.append(Import(module, node.lineno, node.args[0].value, None, runtime))
        elif (path.name == "__init__.py" and isinstance(node, ast.Constant) and isinstance(node.value, str)
              and node.value in modules and node.value != module):
            imports.append(Import(module, node.lineno, node.value, None, runtime))   # a lazy face's table

    def dotted(expr: ast.expr) -> str | None:
        if isinstance(expr, ast.Name):
            return bound.get(expr.id)
        if isinstance(expr, ast.Attribute):
            head = dotted(expr.value)
            return None if head is None else f"{head}.{expr.attr}"
        return None

    private_uses = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            owner = dotted(node.value)
            if owner is not None and (owner, node.attr) not in PUBLIC_UNDERSCORED:
                runtime = runtime_of.get(id(node), True)
                private_uses.append(Import(module, node.lineno, owner, node.attr, runtime))
    return imports, private_uses


def import_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES):
    """(modules, imports, private attribute uses) of ``packages`` under ``root``."""
    modules = discover(root, packages)
    imports, uses = [], []
    for module, path in modules.items():
        found, private = module_imports(module, path, modules)
        imports += found
        uses += private
    return modules, imports, uses


# the standard library's documented public names that begin with an underscore
PUBLIC_UNDERSCORED = {("os", "_exit")}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _under(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


# ---- the checks (each returns its failures, one message each) --------------------------------------
def cycles(modules: dict[str, Path], imports: list[Import]) -> list[str]:
    """Every strongly connected set of project modules, as the shortest cycle through each of its
    modules (a → b → a), with the line of each import along it."""
    edges: dict[str, dict[str, int]] = {m: {} for m in modules}
    for imp in imports:
        if imp.runtime and imp.target in modules and imp.target != imp.source:
            edges[imp.source].setdefault(imp.target, imp.line)
    found: dict[tuple[str, ...], str] = {}
    for start in modules:
        parent = {start: None}
        queue = deque([start])
        closing = None
        while queue and closing is None:
            here = queue.popleft()
            for nxt in edges[here]:
                if nxt == start:
                    closing = here
                    break
                if nxt not in parent:
                    parent[nxt] = here
                    queue.append(nxt)
        if closing is None:
            continue
        path = [closing]
        while path[-1] != start:
            path.append(parent[path[-1]])
        path = [*path[::-1], start]
        ring = path[:-1]
        k = ring.index(min(ring))                  # one spelling per cycle, whatever its start
        key = tuple(ring[k:] + ring[:k])
        steps = " → ".join(f"{a} (line {edges[a][b]})" for a, b in zip(key, key[1:] + key[:1], strict=True))
        found.setdefault(key, f"import cycle: {steps} → {key[0]}")
    return sorted(found.values())


def private_imports(modules: dict[str, Path], imports: list[Import], uses: list[Import]) -> list[str]:
    """Imports of another module's ``_private`` names, and ``_private`` modules from outside their
    package."""
    out = []
    for imp in imports + uses:
        if imp.name is not None and _private(imp.name):
            out.append(f"{imp.where()}: a private name of another module")
            continue
        parts = imp.target.split(".")
        for k, part in enumerate(parts):
            if _private(part) and not _under(imp.source, ".".join(parts[:k])):
                out.append(f"{imp.where()}: a private module, from outside {'.'.join(parts[:k])}")
                break
    return sorted(set(out))


def icesim_takes_only_the_contract(imports: list[Import]) -> list[str]:
    return sorted({f"{imp.where()}: icesim may take from estimator only {', '.join(ICESIM_MAY_IMPORT)}"
                   for imp in imports if _under(imp.source, "icesim") and _under(imp.target, "estimator")
                   and not any(_under(imp.target, ok) for ok in ICESIM_MAY_IMPORT)})


def estimator_stands_alone(imports: list[Import]) -> list[str]:
    return sorted({f"{imp.where()}: estimator may not import {imp.target.split('.')[0]}"
                   for imp in imports if _under(imp.source, "estimator")
                   and (_under(imp.target, "icesim") or _under(imp.target, "experiments"))})


def long_modules(paths: dict[str, Path], limit: int = MAX_LINES) -> list[str]:
    out = []
    for module, path in paths.items():
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > limit:
            out.append(f"{module} ({path.name}) has {n} lines, over {limit}: split it by role")
    return out


def _report(failures: list[str]) -> str:
    return f"{len(failures)} found:\n  " + "\n  ".join(failures)


# ---- the project ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def project():
    return import_graph()


def test_the_graph_sees_the_whole_project(project):
    modules, imports, _ = project
    assert {"icesim", "estimator", "experiments", "benchmarks", "estimator.fit", "icesim.simulate"} \
        <= set(modules)
    targets = {(imp.source, imp.target) for imp in imports}
    assert ("benchmarks.fit_scaling", "benchmarks.problems") in targets      # inside a function
    assert ("icesim", "icesim.simulate") in targets                          # the lazy face's table


def test_no_import_cycles(project):
    modules, imports, _ = project
    found = cycles(modules, imports)
    assert not found, _report(found)


def test_no_module_imports_another_modules_private_names(project):
    modules, imports, uses = project
    found = private_imports(modules, imports, uses)
    assert not found, _report(found)


def test_icesim_takes_only_the_survey_contract_from_estimator(project):
    found = icesim_takes_only_the_contract(project[1])
    assert not found, _report(found)


def test_estimator_imports_neither_icesim_nor_experiments(project):
    found = estimator_stands_alone(project[1])
    assert not found, _report(found)


def test_no_module_over_500_lines(project):
    modules = dict(project[0])
    modules.update({f"tests.{p.stem}": p for p in sorted((ROOT / "tests").glob("*.py"))})
    found = long_modules(modules)
    assert not found, _report(found)


# ---- the checker on a synthetic package -------------------------------------------------------------
SYNTHETIC = {
    "alpha/__init__.py": '_LAZY = {"run": "alpha.face_target"}\n'
                         'def __getattr__(name):\n    import importlib\n'
                         '    return getattr(importlib.import_module(_LAZY[name]), name)\n',
    "alpha/face_target.py": "def run():\n    return 1\n",
    "alpha/one.py": "from . import two\n",
    "alpha/two.py": "def later():\n    from alpha.one import thing\n    return thing\n",
    "alpha/sub/__init__.py": "",
    "alpha/sub/deep.py": "from ..two import later\nfrom .. import one as first\n"
                         "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from alpha import three\n",
    "alpha/three.py": "import alpha.sub.deep\nfrom alpha.two import _helper\nimport alpha.one as o\n"
                      "x = o._secret + o.__name__.__len__()\nfrom alpha._impl import y\n",
    "alpha/_impl.py": "y = 1\n",
    "beta/__init__.py": "from alpha._impl import y\nfrom __future__ import annotations\n" + "\n" * 30,
    "beta/user.py": "from alpha import run\nfrom beta.gamma import *\n",
    "beta/gamma.py": "import alpha.sub\n",
}


@pytest.fixture
def synthetic(tmp_path):
    for name, text in SYNTHETIC.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path, import_graph(tmp_path, ("alpha", "beta"))


def test_the_graph_builder_resolves_relative_function_level_and_lazy_imports(synthetic):
    _, (modules, imports, uses) = synthetic
    assert set(modules) == {"alpha", "alpha.face_target", "alpha.one", "alpha.two", "alpha.sub",
                            "alpha.sub.deep", "alpha.three", "alpha._impl", "beta", "beta.user", "beta.gamma"}
    edges = {(i.source, i.target, i.name, i.line) for i in imports}
    assert ("alpha.one", "alpha.two", None, 1) in edges                    # from . import two
    assert ("alpha.two", "alpha.one", "thing", 2) in edges                 # inside a function
    assert ("alpha.sub.deep", "alpha.two", "later", 1) in edges            # from ..two import later
    assert ("alpha.sub.deep", "alpha.one", None, 2) in edges               # from .. import one
    assert ("alpha", "alpha.face_target", None, 1) in edges                # the lazy face's table
    assert ("beta.user", "alpha", "run", 1) in edges and ("beta.gamma", "alpha.sub", None, 1) in edges
    assert not any(i.target == "__future__" for i in imports)
    typing_only = next(i for i in imports if i.source == "alpha.sub.deep" and i.target == "alpha.three")
    assert typing_only.runtime is False
    assert {(u.source, u.target, u.name, u.line) for u in uses} == {
        ("alpha.three", "alpha.one", "_secret", 4)}


def test_the_checks_find_what_they_should(synthetic):
    _, (modules, imports, uses) = synthetic
    assert cycles(modules, imports) == ["import cycle: alpha.one (line 1) → alpha.two (line 2) → alpha.one"]
    assert private_imports(modules, imports, uses) == [
        "alpha.three (line 2) imports alpha.two._helper: a private name of another module",
        "alpha.three (line 4) imports alpha.one._secret: a private name of another module",
        "beta (line 1) imports alpha._impl.y: a private module, from outside alpha",
    ]
    assert long_modules(modules, limit=30) == ["beta (__init__.py) has 32 lines, over 30: split it by role"]
    fake = [Import("icesim.sensors", 3, "estimator.io.records", "Survey"),
            Import("icesim.sensors", 4, "estimator", "fit"),
            Import("icesim.cli", 9, "estimator.commandline", None),
            Import("estimator.fit", 7, "experiments.metrics", "evaluate"),
            Import("estimator.io", 2, "estimator.frames", None),
            Import("experiments.run", 5, "icesim", "simulate")]
    assert icesim_takes_only_the_contract(fake) == [
        "icesim.sensors (line 4) imports estimator.fit: icesim may take from estimator only estimator.io, "
        "estimator.errors, estimator.frames, estimator.commandline, estimator.lazy"]
    assert estimator_stands_alone(fake) == [
        "estimator.fit (line 7) imports experiments.metrics.evaluate: estimator may not import experiments"]
