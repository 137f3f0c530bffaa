"""The installed package: ``gcal.factors`` (from the top-level folder ``factors/``), and its import layers."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# What the factors may import from gcal: its lowest layers only, so that no cycle can form.
FACTOR_IMPORTS = {"gcal.model.lie", "gcal.model.parameters", "gcal.model.legs", "gcal.model.file_values", "gcal.errors"}


def _run(code, cwd):
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_factors_are_installed_as_gcal_factors(tmp_path):
    """Outside the source tree ``import gcal.factors`` works and a top-level ``factors`` does not exist."""
    ok = _run("import gcal.factors.position, gcal.factors; print(gcal.factors.__name__)", tmp_path)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.strip() == "gcal.factors"
    missing = _run("import factors", tmp_path)
    assert missing.returncode != 0
    assert "No module named 'factors'" in missing.stderr


def _gcal_imports(path: Path) -> set[str]:
    """The gcal modules a source file imports (at any depth: imports inside functions count)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("gcal"):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.startswith("gcal"))
    return names


@pytest.mark.parametrize("path", sorted((ROOT / "factors").glob("*.py")), ids=lambda p: p.name)
def test_factors_use_only_the_lowest_layers(path):
    used = {m for m in _gcal_imports(path) if not m.startswith("gcal.factors")}
    assert used <= FACTOR_IMPORTS, f"{path.name} imports {sorted(used - FACTOR_IMPORTS)}"


def test_no_import_cycle_between_modules():
    """The module-level imports of gcal and gcal.factors form a graph without cycles."""
    files = list((ROOT / "gcal").rglob("*.py")) + list((ROOT / "factors").glob("*.py"))
    graph = {}
    for f in files:
        top = set()
        for node in ast.parse(f.read_text()).body:        # module level only: lazy imports break cycles on purpose
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("gcal"):
                top.add(node.module)
            elif isinstance(node, ast.Import):
                top.update(a.name for a in node.names if a.name.startswith("gcal"))
        graph[_module_of(f)] = {m for m in top if m != "gcal"}
    state = {}

    def visit(m, path):
        if state.get(m) == "done":
            return
        assert state.get(m) != "open", "import cycle: " + " -> ".join(path + [m])
        state[m] = "open"
        for dep in sorted(graph.get(m, ())):
            visit(dep, path + [m])
        state[m] = "done"

    for m in sorted(graph):
        visit(m, [])


def test_every_subpackage_is_in_the_wheel():
    """``pip install .`` installs only the packages pyproject.toml lists: a new gcal/<sub>/ must be listed too."""
    import tomllib
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"gcal." + ".".join(p.parent.relative_to(ROOT / "gcal").parts)
             for p in (ROOT / "gcal").rglob("__init__.py") if p.parent != ROOT / "gcal"}
    assert found | {"gcal", "gcal.factors"} == listed


def _sources():
    return sorted(list((ROOT / "gcal").rglob("*.py")) + list((ROOT / "factors").glob("*.py")))


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_and_functions_stay_small(path):
    """No module over 400 lines; no function over 60 lines unless its docstring says why ("Longer than 60 lines: …")."""
    source = path.read_text()
    assert source.count("\n") <= 400, f"{path.name} has {source.count(chr(10))} lines"
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            reason = "Longer than 60 lines" in " ".join((ast.get_docstring(node) or "").split())
            assert length <= 60 or reason, f"{path.name}: {node.name} has {length} lines and no reason"


# The layers of docs/architecture.md, lowest first. A module may import its own layer and the layers below it,
# never one above (imports inside functions count too: a lazy import is still a dependency).
LAYERS = (
    ("errors", ("gcal.errors", "gcal.text")),
    ("model", ("gcal.model",)),
    ("factors", ("gcal.factors",)),
    ("io", ("gcal.io",)),
    ("estimation", ("gcal.estimation",)),
    ("simulation", ("gcal.simulation",)),
    ("analysis", ("gcal.analysis",)),
    ("planning", ("gcal.planning",)),
    ("report", ("gcal.report",)),
    ("api", ("gcal.api", "gcal.arguments", "gcal.synthetic", "gcal.tracker_samples", "gcal.drift_samples")),
    ("cli", ("gcal.cli", "gcal.__main__")),
)


def _layer(module: str) -> int | None:
    for rank, (_, prefixes) in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return rank
    return None


def _module_of(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    parts = ("gcal",) + parts if parts[0] == "factors" else parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_every_module_has_a_layer():
    missing = [_module_of(p) for p in _sources() if _module_of(p) != "gcal" and _layer(_module_of(p)) is None]
    assert not missing, f"modules in no layer of docs/architecture.md: {missing}"


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_a_module_imports_only_its_layer_and_those_below(path):
    me = _module_of(path)
    if me == "gcal":
        return
    above = sorted(m for m in _gcal_imports(path) if m != "gcal" and (_layer(m) or 0) > _layer(me))
    assert not above, f"{me} ({LAYERS[_layer(me)][0]}) imports from layers above it: {above}"


def test_the_layer_check_sees_a_violation(tmp_path):
    """The check above can fail: a model module importing the estimation layer is caught."""
    bad = tmp_path / "bad.py"
    bad.write_text("from gcal.estimation.graph import Problem\n")
    assert _layer("gcal.model.robot") < _layer(next(iter(_gcal_imports(bad))))


def _private_imports(path: Path) -> list[str]:
    """``module.name`` of every private name (``_x``, not a dunder such as ``__version__``) imported from gcal."""
    private = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("gcal"):
            private += [f"{node.module}.{a.name}" for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    return private


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_private_name_is_imported_from_another_module(path):
    """``from gcal.x import _name`` is refused: a private name stays in its module."""
    assert not _private_imports(path), f"{path.relative_to(ROOT)} imports private names {_private_imports(path)}"


def test_the_private_name_check_sees_one(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from gcal import __version__\nfrom gcal.estimation.lm import _hidden, public\n")
    assert _private_imports(bad) == ["gcal.estimation.lm._hidden"]
