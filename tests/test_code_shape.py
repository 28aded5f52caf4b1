"""The shape of the library's code: every module of ``sysid/`` says in one ``__all__`` what it
offers, and no function is longer than a reader takes in at once or takes more arguments than a
caller can keep apart.

* ``__all__`` is assigned exactly once, at module level; every name it lists is defined in the
  module (a function, a class or an assignment; in a package's ``__init__`` also a name it imports
  or a submodule); every public function and class the module defines is listed; a package lists
  every public submodule.
* A function has at most :data:`MAX_FUNCTION_LINES` lines, counted from its ``def`` line to the
  last line of its body with the docstring's lines excluded (comments and blank lines count), and
  at most :data:`MAX_PARAMETERS` parameters (``self`` and ``cls`` excluded; ``*args`` and
  ``**kwargs`` count one each).

Both checkers run on small synthetic sources first, so the tests show they can fail.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

MAX_FUNCTION_LINES = 80

MAX_PARAMETERS = 8

# Modules of the identification area whose __all__ is not yet converted to the rule
# (none, twice, or not listing what they define). Each entry must still fail the rule: once its
# module passes, the test below asks for the entry to be removed.
ALL_NOT_YET_CONVERTED: set[str] = set()

# Functions not yet converted to the
# size rule ("path:qualified name"); each entry must still break it.
FUNCTIONS_NOT_YET_CONVERTED: set[str] = set()

LIBRARY = sorted((ROOT / "sysid").rglob("*.py"))


def _rel(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix()


# ------------------------------------------------------------------------------------- __all__


def _all_assignments(tree: ast.Module) -> list[ast.stmt]:
    """Every statement that binds ``__all__``, at any depth (a second one in an ``if`` counts too)."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
            targets = [node.target]
        else:
            continue
        if any(isinstance(t, ast.Name) and t.id == "__all__" for t in targets):
            found.append(node)
    return found


def _defined(tree: ast.Module) -> tuple[set[str], set[str], set[str]]:
    """(names defined at module level, names imported at module level, public functions and classes)."""
    defined, imported, public = set(), set(), set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(node.name)
            if not node.name.startswith("_"):
                public.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                defined.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            imported.update((a.asname or a.name).split(".")[0] for a in node.names)
    return defined, imported, public


def _submodules(init: Path) -> set[str]:
    pkg = init.parent
    mods = {p.stem for p in pkg.glob("*.py") if p.name != "__init__.py"}
    return mods | {p.name for p in pkg.iterdir() if (p / "__init__.py").is_file()}


def all_problems(path: Path, root: Path) -> list[str]:
    """Every way ``path`` breaks the ``__all__`` rule of the module docstring, one line each."""
    rel = _rel(path, root)
    tree = ast.parse(path.read_text())
    assignments = _all_assignments(tree)
    if not assignments:
        return [f"{rel}: no __all__"]
    problems = []
    if len(assignments) > 1:
        lines = ", ".join(str(a.lineno) for a in assignments)
        problems.append(f"{rel}: __all__ assigned {len(assignments)} times (lines {lines}); the last hides the others")
    last = assignments[-1]
    if not (isinstance(last, ast.Assign) and last in tree.body):
        return [*problems, f"{rel}:{last.lineno}: __all__ must be one list or tuple of names at module level"]
    try:
        listed = ast.literal_eval(last.value)
    except ValueError:
        return [*problems, f"{rel}:{last.lineno}: __all__ must be a literal list or tuple of names"]
    defined, imported, public = _defined(tree)
    is_package = path.name == "__init__.py"
    known = defined | (imported | _submodules(path) if is_package else set())
    problems += [f"{rel}: __all__ lists {name!r}, which the module does not define" for name in listed
                 if name not in known]
    problems += [f"{rel}: {name} is defined but not in __all__" for name in sorted(public - set(listed))]
    if is_package:
        problems += [f"{rel}: submodule {name} is not in __all__" for name in sorted(_submodules(path))
                     if not name.startswith("_") and name not in listed]
    return problems


def test_the_all_checker_catches_each_breach(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    sources = {
        "__init__.py": '__all__ = ["listed"]\n',
        "listed.py": "",
        "unlisted.py": "",
        "none.py": "def f():\n    pass\n",
        "twice.py": '__all__ = ["f", "g"]\n\n__all__ = ["f"]\n\ndef f():\n    pass\n\ndef g():\n    pass\n',
        "ghost.py": 'from os import path\n\n__all__ = ["f", "path", "ghost"]\n\ndef f():\n    pass\n',
        "hidden.py": '__all__ = ["f"]\n\ndef f():\n    pass\n\nclass Shown:\n    pass\n\ndef _private():\n    pass\n',
        "good.py": '__all__ = ["LIMIT", "Thing", "f"]\n\nLIMIT = 3\n\nclass Thing:\n    pass\n\n'
                   'def f():\n    pass\n\ndef _helper():\n    pass\n',
    }
    for name, text in sources.items():
        (pkg / name).write_text(text)
    found = {name: all_problems(pkg / name, tmp_path) for name in sources}
    assert found["__init__.py"] == [
        "pkg/__init__.py: submodule ghost is not in __all__",
        "pkg/__init__.py: submodule good is not in __all__",
        "pkg/__init__.py: submodule hidden is not in __all__",
        "pkg/__init__.py: submodule none is not in __all__",
        "pkg/__init__.py: submodule twice is not in __all__",
        "pkg/__init__.py: submodule unlisted is not in __all__",
    ]
    assert found["none.py"] == ["pkg/none.py: no __all__"]
    assert found["twice.py"] == ["pkg/twice.py: __all__ assigned 2 times (lines 1, 3); the last hides the others",
                                 "pkg/twice.py: g is defined but not in __all__"]
    # an imported name is not defined by a plain module (a re-export shim)
    assert found["ghost.py"] == ["pkg/ghost.py: __all__ lists 'path', which the module does not define",
                                 "pkg/ghost.py: __all__ lists 'ghost', which the module does not define"]
    assert found["hidden.py"] == ["pkg/hidden.py: Shown is defined but not in __all__"]
    assert found["good.py"] == [] and found["listed.py"] == ["pkg/listed.py: no __all__"]


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: _rel(p, ROOT))
def test_every_module_lists_what_it_offers_once(path):
    problems = all_problems(path, ROOT)
    if _rel(path, ROOT) in ALL_NOT_YET_CONVERTED:
        assert problems, f"{_rel(path, ROOT)} now follows the rule: remove it from ALL_NOT_YET_CONVERTED"
        return
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------------------------- size


def _docstring_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    first = node.body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        return first.end_lineno - first.lineno + 1
    return 0


def function_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines from the ``def`` line to the end of the body, the docstring's lines excluded."""
    return node.end_lineno - node.lineno + 1 - _docstring_lines(node)


def function_parameters(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Parameters, ``self`` and ``cls`` excluded; ``*args`` and ``**kwargs`` one each."""
    a = node.args
    names = [p.arg for p in (*a.posonlyargs, *a.args)]
    n = len(names) - (1 if names and names[0] in ("self", "cls") else 0)
    return n + len(a.kwonlyargs) + (a.vararg is not None) + (a.kwarg is not None)


def _functions(tree: ast.Module):
    """(qualified name, node) of every function and method, nested ones included."""
    def walk(body, prefix):
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield f"{prefix}{node.name}", node
                yield from walk(node.body, f"{prefix}{node.name}.")
            elif isinstance(node, ast.ClassDef):
                yield from walk(node.body, f"{prefix}{node.name}.")
            elif hasattr(node, "body") and not isinstance(node, ast.Lambda):  # if/try/with blocks
                for field in ("body", "orelse", "finalbody", "handlers"):
                    yield from walk(getattr(node, field, []), prefix)

    yield from walk(tree.body, "")


def size_problems(path: Path, root: Path) -> dict[str, str]:
    """``{"path:qualified name": what it breaks}`` for every function of ``path`` over a limit."""
    out = {}
    for name, node in _functions(ast.parse(path.read_text())):
        lines, params = function_lines(node), function_parameters(node)
        broken = []
        if lines > MAX_FUNCTION_LINES:
            broken.append(f"{lines} lines (at most {MAX_FUNCTION_LINES}, docstring excluded)")
        if params > MAX_PARAMETERS:
            broken.append(f"{params} parameters (at most {MAX_PARAMETERS}, self and cls excluded)")
        if broken:
            out[f"{_rel(path, root)}:{name}"] = f"line {node.lineno}: " + " and ".join(broken)
    return out


def test_the_size_checker_counts_lines_without_the_docstring_and_parameters_without_self(tmp_path):
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))
    doc = '    """A docstring\n\n    of four lines.\n    """\n'
    params = ", ".join(f"p{i}" for i in range(MAX_PARAMETERS))
    source = (
        f"def fits({params}):\n{doc}{body}\n\n"  # 80 lines of code, 84 with the docstring
        f"def too_long():\n{body}\n    x = 1\n\n"  # 81
        f"def too_many({params}, *, extra):\n    pass\n\n"
        f"def star_args({params}, *args):\n    pass\n\n"
        "class C:\n"
        f"    def method(self, {params}):\n        pass\n\n"
        f"    def crowded(self, {params}, **kw):\n        pass\n\n"
        "def outer():\n"
        f"    def inner({params}, last):\n        pass\n"
    )
    (tmp_path / "m.py").write_text(source)
    found = size_problems(tmp_path / "m.py", tmp_path)
    assert sorted(found) == ["m.py:C.crowded", "m.py:outer.inner", "m.py:star_args", "m.py:too_long", "m.py:too_many"]
    assert "81 lines" in found["m.py:too_long"] and "9 parameters" in found["m.py:too_many"]


@pytest.mark.parametrize("path", LIBRARY, ids=lambda p: _rel(p, ROOT))
def test_no_library_function_is_over_80_lines_or_8_parameters(path):
    found = size_problems(path, ROOT)
    rel = _rel(path, ROOT)
    waiting = {k for k in FUNCTIONS_NOT_YET_CONVERTED if k.startswith(f"{rel}:")}
    stale = sorted(waiting - set(found))
    assert not stale, f"{stale} now keep the limits: remove them from FUNCTIONS_NOT_YET_CONVERTED"
    problems = [f"{name}: {what}" for name, what in sorted(found.items()) if name not in waiting]
    assert not problems, "\n".join(problems)


# ------------------------------------------------------------------------- the identification

IDENTIFICATION = ROOT / "sysid" / "identification"

MAX_IDENTIFICATION_FUNCTION_LINES = 60

MAX_IDENTIFY_LINES = 40

MAX_IDENTIFICATION_LINES = 4000


def test_no_identification_function_is_over_60_lines():
    long = {}
    for path in sorted(IDENTIFICATION.glob("*.py")):
        for name, node in _functions(ast.parse(path.read_text())):
            if function_lines(node) > MAX_IDENTIFICATION_FUNCTION_LINES:
                long[f"{_rel(path, ROOT)}:{name}"] = function_lines(node)
    assert not long, f"over {MAX_IDENTIFICATION_FUNCTION_LINES} lines (docstring excluded): {long}"


def test_identify_reads_as_the_pipeline():
    tree = ast.parse((IDENTIFICATION / "identify.py").read_text())
    (node,) = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "identify"]
    assert function_lines(node) <= MAX_IDENTIFY_LINES


def test_the_identification_is_at_most_4000_lines():
    """Every line counts here: code, docstrings, comments and blank lines."""
    total = sum(len(p.read_text().splitlines()) for p in IDENTIFICATION.rglob("*.py"))
    assert total <= MAX_IDENTIFICATION_LINES, f"sysid/identification is {total} lines"
