"""The architecture, enforced: imports go only downwards through the layers of ``sysid/``,
identification and teleoperation never import each other, no import cycle (module-level or inside a
function), and no private ``_name`` is imported from another module.

The checker is exercised on a tiny synthetic package first, so the test shows it can fail.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

# A module's layer is the longest matching prefix; a module may import only from its own layer or
# a lower one. Areas of the same layer listed in EXCLUSIVE may not import each other.
SYSID_LAYERS = {
    "sysid": 0,
    "sysid.io": 1,
    "sysid.identification": 2,
    "sysid.multiaxis": 2,
    "sysid.teleoperation": 2,
    "sysid.cancellation": 3,
    "sysid.plots": 4,
    "sysid.pipeline": 4,
}
EXCLUSIVE = [("sysid.identification", "sysid.teleoperation"), ("sysid.multiaxis", "sysid.teleoperation")]


def _modules(root: Path, package: str) -> dict[str, Path]:
    out = {}
    for path in (root / package).rglob("*.py"):
        parts = path.relative_to(root).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(path: Path, name: str, known: set[str]):
    """(imported module, imported names, line) for every import in the file, at any depth."""
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, [], node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = [a.name for a in node.names]
            yield mod, names, node.lineno
            for n in names:  # ``from pkg import module``
                if f"{mod}.{n}" in known:
                    yield f"{mod}.{n}", [], node.lineno


def _layer(name: str, layers: dict[str, int]) -> tuple[str, int]:
    best = max((p for p in layers if name == p or name.startswith(p + ".")), key=len)
    return best, layers[best]


def check_package(root: Path, package: str, layers: dict[str, int], exclusive=()) -> list[str]:
    """Every violation of the rules in the module docstring, one line each."""
    mods = _modules(root, package)
    known = set(mods)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    problems = []
    for name, path in sorted(mods.items()):
        area, level = _layer(name, layers)
        for mod, names, line in _imports(path, name, known):
            if mod not in known or mod == name:
                continue
            where = f"{path.relative_to(root)}:{line}"
            for n in names:
                if n.startswith("_") and not (n.startswith("__") and n.endswith("__")):
                    problems.append(f"{where}: imports the private name {n} from {mod}")
            graph[name].add(mod)
            other, other_level = _layer(mod, layers)
            if other_level > level:
                problems.append(f"{where}: {name} (layer {level}) imports {mod} from higher layer {other_level}")
            for a, b in exclusive:
                if {area, other} == {a, b}:
                    problems.append(f"{where}: {area} imports {other}; the two areas never meet")
    # cycles (Tarjan's strongly connected components)
    index, low, stack, on, sccs = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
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
                sccs.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    problems += [f"import cycle: {' <-> '.join(c)}" for c in sccs]
    return problems


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_the_checker_catches_a_cycle_an_upward_import_a_crossing_and_a_private_name(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/base.py": "def helper():\n    from pkg.top.ui import show  # upward, inside a function\n",
        "pkg/left/__init__.py": "",
        "pkg/left/a.py": "from pkg.left.b import thing\n",
        "pkg/left/b.py": "from pkg.left import a\nthing = 1\n",
        "pkg/right/__init__.py": "",
        "pkg/right/c.py": "from pkg.left.a import thing\nfrom pkg.base import _secret\n",
        "pkg/top/__init__.py": "",
        "pkg/top/ui.py": "from pkg.base import helper\n\ndef show():\n    pass\n",
    })
    layers = {"pkg": 0, "pkg.left": 1, "pkg.right": 1, "pkg.top": 2}
    problems = check_package(tmp_path, "pkg", layers, [("pkg.left", "pkg.right")])
    text = "\n".join(problems)
    assert "pkg.base (layer 0) imports pkg.top.ui from higher layer 2" in text
    assert "import cycle: pkg.left.a <-> pkg.left.b" in text
    assert "import cycle: pkg.base <-> pkg.top.ui" in text
    assert "pkg.right imports pkg.left; the two areas never meet" in text
    assert "imports the private name _secret from pkg.base" in text
    assert len(problems) == 5, problems


def test_a_clean_synthetic_package_passes(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "from pkg.base import helper\n",
        "pkg/base.py": "def helper():\n    return 1\n",
        "pkg/left/__init__.py": "",
        "pkg/left/a.py": "from pkg.base import helper\n\ndef f():\n    from pkg.left.b import g\n",
        "pkg/left/b.py": "def g():\n    pass\n",
    })
    assert check_package(tmp_path, "pkg", {"pkg": 0, "pkg.left": 1}) == []


def test_sysid_is_layered():
    problems = check_package(ROOT, "sysid", SYSID_LAYERS, EXCLUSIVE)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("package", ["cli"])
def test_cli_imports_no_private_library_name(package):
    problems = [p for p in check_package(ROOT, package, {package: 0}) if "private" in p]
    for path in (ROOT / package).glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("sysid"):
                problems += [f"{path.name}:{node.lineno}: imports {a.name} from {node.module}" for a in node.names
                             if a.name.startswith("_") and not a.name.startswith("__")]
    assert not problems, "\n".join(problems)
