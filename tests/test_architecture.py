"""The shape of the package: no import cycle, nothing imports the CLI, the core imports with
numpy and scipy alone, and the subpackages keep to their layers."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pendulum_id

SRC = Path(pendulum_id.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The module of ours ``name`` refers to (the longest prefix that is one)."""
    parts = name.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in MODULES:
            return cand
        parts.pop()
    return None


def imports_of(module: str) -> set[str]:
    """Every module of ours that ``module`` imports, at the top or inside a function."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
            and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
    for node in ast.walk(tree):
        if id(node) in skip:            # typing only, never run
            continue
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            # a name that is a module of ours is that module, else it comes from ``base``
            names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base
                     for a in node.names]
        else:
            continue
        for n in names:
            r = _resolve(n) if n.startswith("pendulum_id") else None
            if r is not None and r != module:
                out.add(r)
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_walker_sees_the_imports():
    # a walker that found nothing would pass every test below
    assert "pendulum_id.core.errors" in GRAPH["pendulum_id.core.validation"]
    assert "pendulum_id.methods.paper.stream" in GRAPH["pendulum_id.methods"]
    assert "pendulum_id.io.plots" in GRAPH["pendulum_id.core.result"]   # inside plot()
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle():
    assert _cycles(GRAPH) == []


def test_nothing_imports_the_cli():
    # ``python -m pendulum_id`` is the command line's own entry point
    offenders = sorted(m for m, deps in GRAPH.items()
                       if not m.startswith(("pendulum_id.cli", "pendulum_id.__main__"))
                       and any(d.startswith("pendulum_id.cli") for d in deps))
    assert offenders == []


def test_layers():
    """core imports nothing above it; methods import only core and methods."""
    def above(m: str, allowed: tuple[str, ...]) -> list[str]:
        return sorted(d for d in GRAPH[m] if not d.startswith(allowed))
    for m in GRAPH:
        if m.startswith("pendulum_id.core"):
            # Result.plot hands off to the plotting module (matplotlib, inside the method)
            extra = ("pendulum_id.io.plots",) if m == "pendulum_id.core.result" else ()
            assert above(m, ("pendulum_id.core",) + extra) == [], m
        if m.startswith("pendulum_id.methods"):
            assert above(m, ("pendulum_id.core", "pendulum_id.methods")) == [], m


def loaded_after(code: str, modules: tuple[str, ...]) -> list[str]:
    """Which of ``modules`` a fresh interpreter has loaded after running ``code``."""
    probe = (code + "\nimport json, sys\n"
             f"print(json.dumps([m for m in {modules!r} if m in sys.modules]))\n")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_core_imports_with_numpy_and_scipy_alone():
    """``import pendulum_id`` and an analysis load no optional dependency."""
    code = ("import pendulum_id\n"
            "from pendulum_id.sim.simulate import SimulationConfig, simulate\n"
            "rec, _ = simulate(SimulationConfig(duration=8.0, seed=1))\n"
            "pendulum_id.analyze(rec, radius=0.42, method='paper')")
    optional = ("matplotlib", "pandas", "serial", "starlette", "uvicorn", "httpx", "pyarrow",
                "dask", "distributed", "numba")
    assert loaded_after(code, optional) == []


#: what a function may import for itself: the optional dependencies, the scipy packages that
#: are slow to import and needed by one step only (scipy.signal, 0.6 s, the free-swing analysis;
#: scipy.optimize, 0.4 s, the damping fit; scipy.special, 0.3 s, the period at an amplitude;
#: scipy.integrate, the simulator), Result.plot's hand-off to the plotting module, and the
#: improved method's compiled loops (the module that imports numba) and its limit of BLAS's
#: threads (threadpoolctl)
LAZY_OK = ("matplotlib", "pandas", "serial", "starlette", "uvicorn", "scipy.signal", "pyarrow",
           "dask", "distributed", "scipy.optimize", "scipy.special", "scipy.integrate", "numba",
           "threadpoolctl")


def test_imports_inside_functions_only_for_optional_dependencies():
    offenders = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom):
                    name = node.module or ""
                elif isinstance(node, ast.Import):
                    name = node.names[0].name
                else:
                    continue
                allowed = name.startswith(LAZY_OK) or (
                    module == "pendulum_id.core.result" and name == "pendulum_id.io") or (
                    module == "pendulum_id.methods.eomfit.motion"
                    and name == "pendulum_id.methods.eomfit" and node.names[0].name == "kernels")
                if not allowed:
                    offenders.append(f"{module}:{node.lineno} {name}")
    assert offenders == []


def test_the_command_line_starts_without_optional_dependencies():
    optional = ("matplotlib", "pandas", "serial", "starlette", "uvicorn", "scipy.signal",
                "pyarrow", "dask", "distributed", "scipy.optimize", "scipy.special",
                "scipy.integrate", "numba")
    assert loaded_after("import pendulum_id.cli", optional) == []
