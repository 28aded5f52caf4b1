"""Issue 6: no code path deserialises with pickle or evaluates input; heavy imports stay lazy."""

import ast

import pytest

from tests.conftest import ROOT

SOURCES = sorted((ROOT / "sysid").rglob("*.py")) + sorted((ROOT / "cli").glob("*.py"))
# sysid/teleoperation/scalar_loop.py compiles the single-run tick loop from its own templates, once per
# configuration (filter orders, delay, which terms are present, which of the constant TRACE_SIGNALS
# are recorded); every number reaches the loop as a value in a dict, never as source text, so no
# byte of any input file is ever compiled. test_scalar_loop_source_holds_no_input_data checks that.
COMPILES_OWN_TEMPLATES = {"scalar_loop.py"}


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_pickle_no_eval(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            assert not any(n.split(".")[0] in ("pickle", "marshal", "shelve", "dill") for n in names), ast.dump(node)
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Name):  # the builtins (re.compile and the like are fine)
                banned = ("eval", "__import__") if path.name in COMPILES_OWN_TEMPLATES else (
                    "eval", "exec", "compile", "__import__")
                assert f.id not in banned, f"{path.name}:{node.lineno} calls {f.id}"
            if isinstance(f, ast.Attribute):
                assert f.attr not in ("eval", "exec"), f"{path.name}:{node.lineno} calls .{f.attr}"
            for kw in node.keywords:  # np.load(..., allow_pickle=True) would unpickle object arrays
                assert not (kw.arg == "allow_pickle" and getattr(kw.value, "value", False) is True), path.name


@pytest.mark.parametrize("path", sorted((ROOT / "cli").glob("*.py")), ids=lambda p: p.name)
def test_cli_modules_import_heavy_libraries_only_inside_commands(path):
    tree = ast.parse(path.read_text())
    for node in tree.body:  # module level only
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] + ([node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            for n in names:
                assert n.split(".")[0] not in ("scipy", "matplotlib", "h5py", "numpy"), f"{path.name} imports {n} at module level"


def test_scalar_loop_source_holds_no_input_data():
    """The compiled loop's text carries no number from the run: two runs that differ in every gain,
    coefficient and parameter but share a configuration compile the very same source, and the only
    literals in it are structural (0, 1, small integers)."""
    from dataclasses import replace

    import numpy as np

    import sysid.teleoperation.scalar_loop as sl
    from sysid.teleoperation.compensators import compensation_for
    from sysid.teleoperation.scenarios import ContactScenario
    from sysid.teleoperation.simulate import simulate
    from sysid.testbed import DEFAULT_TESTBED

    sources = []
    for scale in (1.0, 1.37):
        tb = DEFAULT_TESTBED
        tb = replace(tb, slave=replace(tb.slave, kp=tb.slave.kp * scale),
                     environment=replace(tb.environment, stiffness=tb.environment.stiffness * scale))
        ba = (np.array([1e-6, 2e-6, 1e-6]) * scale, np.array([1.0, -1.9, 0.905]))
        comp = compensation_for("cancellation", tb.loop.rate_hz, cancel_ba=ba)
        sl._CACHE.clear()
        simulate(tb, lam=2.0 * scale, compensation=comp, scenario=ContactScenario(duration_s=0.3),
                 rng=np.random.default_rng(0))
        assert len(sl._CACHE) == 1
        (key,) = sl._CACHE
        sources.append(sl._source(key))
    assert sources[0] == sources[1]
    literals = {n.value for n in ast.walk(ast.parse(sources[0])) if isinstance(n, ast.Constant)
                and isinstance(n.value, (int, float)) and not isinstance(n.value, bool)}
    assert all(float(v).is_integer() and abs(v) <= 16 for v in literals), sorted(literals)
