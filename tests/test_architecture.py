"""The library's tree shows its architecture: no import cycle between modules, no private name
imported across modules, no module over 500 lines, and only the shared vocabulary at the top."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "planecal"
MAX_LINES = 500
#: The top level: the shared vocabulary, the options mechanism, and the two stable import paths
#: of the public API (``planecal.robust.ransac``, ``planecal.refine.refine``).
TOP_LEVEL = {"__init__", "__main__", "calibration", "geometry", "errors", "scan_geometry", "options", "robust", "refine"}


def _modules() -> dict[str, Path]:
    out = {}
    for p in SRC.rglob("*.py"):
        parts = list(p.relative_to(SRC.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(name: str, path: Path, mods: dict):
    """(target module, imported name) of every planecal import of a module, at any depth."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            if not base.startswith("planecal"):
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                yield (sub if sub in mods else base), alias.name
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("planecal"):
                    yield alias.name, None


def _graph():
    """Module -> modules it imports. Importing ``a.b.c`` runs the ``__init__`` of ``a`` and
    ``a.b`` first, so those are edges too, except the importer's own ancestors (Python has
    initialised them before the importer runs)."""
    mods = _modules()
    edges = {}
    for m, p in mods.items():
        own = {".".join(m.split(".")[:k]) for k in range(1, m.count(".") + 1)}
        out = set()
        for t, _ in _imports(m, p, mods):
            parts = t.split(".")
            out |= {".".join(parts[:k]) for k in range(1, len(parts) + 1)}
        edges[m] = {t for t in out if t in mods and t != m and t not in own}
    return mods, edges


def _cycles(edges: dict) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    _, edges = _graph()
    assert _cycles(edges) == []


def test_every_package_imports_on_its_own():
    """A cycle through a package's ``__init__`` shows only when that package is imported first."""
    import subprocess
    import sys

    packages = sorted(m for m, p in _modules().items() if p.name == "__init__.py")
    # one interpreter; before each package, forget every planecal module (third-party imports
    # stay cached, which is what makes this fast): each package is imported first, as a user may
    code = (
        "import importlib, sys\n"
        "for m in sys.argv[1:]:\n"
        "    for k in [k for k in sys.modules if k == 'planecal' or k.startswith('planecal.')]:\n"
        "        del sys.modules[k]\n"
        "    try:\n"
        "        importlib.import_module(m)\n"
        "    except Exception as exc:\n"
        "        print(f'import {m}: {type(exc).__name__}: {exc}')\n"
    )
    r = subprocess.run([sys.executable, "-c", code, *packages], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout == "", r.stdout + r.stderr[-2000:]


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_private_name_is_imported_across_modules():
    mods = _modules()
    found = []
    for m, p in mods.items():
        for target, name in _imports(m, p, mods):
            private_module = any(part.startswith("_") and not part.startswith("__") for part in target.split("."))
            if (name and name.startswith("_") and not name.startswith("__")) or private_module:
                found.append(f"{m} imports {target}.{name}")
    assert found == []


def test_no_module_over_500_lines():
    long = {str(p.relative_to(SRC)): n for p in SRC.rglob("*.py") if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_only_the_shared_vocabulary_is_at_the_top():
    top = {p.stem for p in SRC.glob("*.py")}
    assert top <= TOP_LEVEL, sorted(top - TOP_LEVEL)
