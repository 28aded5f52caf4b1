"""No code path deserialises with pickle, evaluates or compiles code; heavy imports stay lazy."""

import ast
import subprocess
import sys

import pytest

from tests.conftest import ROOT

SOURCES = sorted((ROOT / "sysid").rglob("*.py")) + sorted((ROOT / "cli").glob("*.py"))


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_pickle_no_eval(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names]
            names += [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
            assert not any(n.split(".")[0] in ("pickle", "marshal", "shelve", "dill") for n in names), ast.dump(node)
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name):  # the builtins (re.compile and the like are fine)
                assert f.id not in ("eval", "exec", "compile", "__import__"), f"{path.name}:{node.lineno} calls {f.id}"
            if isinstance(f, ast.Attribute):
                assert f.attr not in ("eval", "exec"), f"{path.name}:{node.lineno} calls .{f.attr}"
            for kw in node.keywords:  # np.load(..., allow_pickle=True) would unpickle object arrays
                assert not (kw.arg == "allow_pickle" and getattr(kw.value, "value", False) is True), path.name


@pytest.mark.parametrize("path", sorted((ROOT / "cli").glob("*.py")), ids=lambda p: p.name)
def test_cli_modules_import_heavy_libraries_only_inside_commands(path):
    tree = ast.parse(path.read_text())
    for node in tree.body:  # module level only
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names]
            names += [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
            for n in names:
                heavy = ("scipy", "matplotlib", "h5py", "numpy")
                assert n.split(".")[0] not in heavy, f"{path.name} imports {n} at module level"


def test_run_controller_reads_the_compensator_names_without_numpy():
    """cli/run_controller.py takes its help text from sysid.teleoperation.compensators.COMPENSATORS at
    import time, so that module must import no numpy (``teleid --help`` imports every command)."""
    code = "import sys, cli.run_controller; assert 'numpy' not in sys.modules, sorted(sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
