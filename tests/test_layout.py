"""The package's layers point one way, and its modules stay small enough to read."""

import ast
import re
from pathlib import Path

import pytest

SRC = Path(__file__).parents[1] / "src" / "amorsyn"

PHYSICS_ENGINES = {"problems/soft_robot/fem.py", "problems/extruder_path/bullet.py", "problems/extruder_path/leash.py"}
"""Simulators whose derivations make them long."""


def _imported_modules(path: Path) -> set[str]:
    """Every amorsyn module a file imports, at any depth (imports inside functions count too)."""
    package = ["amorsyn", *path.relative_to(SRC).parent.parts]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names if alias.name.startswith("amorsyn")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("amorsyn"):
                out.add(name)
                out |= {f"{name}.{alias.name}" for alias in node.names}
    return out


def _modules(under: str = "") -> list[Path]:
    return sorted((SRC / under).rglob("*.py"))


ARCHITECTURE = Path(__file__).parents[1] / "docs" / "architecture.md"
LOCAL_IMPORT_LIMIT = 40
"""Function-local imports of the package's own modules allowed outside cli/ (start-up speed and
optional dependencies only)."""


def _documented_layers() -> dict[str, int]:
    """Top-level module or package name -> layer, from the layer table of docs/architecture.md."""
    text = ARCHITECTURE.read_text()
    table = text[text.index("<!-- layers: read by tests/test_layout.py -->") :]
    layers = {}
    for row in re.findall(r"^\| (\d+) \| (.*?) \|", table, re.M):
        for name in re.findall(r"`([\w.]+)`", row[1]):
            layers[name] = int(row[0])
    return layers


LAYERS = _documented_layers()


def _layer_of(module: str) -> int:
    """The layer of a dotted module name under amorsyn (``amorsyn`` itself is its __init__)."""
    parts = module.split(".")
    return LAYERS["__init__" if len(parts) == 1 else parts[1]]


def _own_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    return ".".join(["amorsyn", *rel.parts])


def test_every_module_belongs_to_one_documented_layer():
    assert LAYERS, "no layer table in docs/architecture.md"
    tops = {p.relative_to(SRC).parts[0].removesuffix(".py") for p in _modules()}
    assert tops == set(LAYERS), f"undocumented: {sorted(tops - set(LAYERS))}; gone: {sorted(set(LAYERS) - tops)}"


def _known(name: str) -> bool:
    """An imported dotted name that is a module of the package (not ``from pkg import function``)."""
    parts = name.split(".")
    return len(parts) == 1 or parts[1] in LAYERS


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_point_down_the_layers(path):
    own = _layer_of(_own_name(path))
    above = sorted(m for m in _imported_modules(path) if _known(m) and _layer_of(m) > own)
    assert not above, f"{path.relative_to(SRC)} (layer {own}) imports {above}"


def _local_own_imports(path: Path) -> list[int]:
    """Line numbers of imports of the package's own modules inside functions."""
    tree = ast.parse(path.read_text())
    lines = set()
    for function in ast.walk(tree):
        if isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(function):
                if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("amorsyn")):
                    lines.add(node.lineno)
                elif isinstance(node, ast.Import) and any(a.name.startswith("amorsyn") for a in node.names):
                    lines.add(node.lineno)
    return sorted(lines)


def test_function_local_imports_of_own_modules_stay_few_outside_the_command_line():
    counts = {
        path.relative_to(SRC).as_posix(): len(_local_own_imports(path))
        for path in _modules()
        if path.relative_to(SRC).parts[0] != "cli"
    }
    total = sum(counts.values())
    worst = sorted(counts.items(), key=lambda kv: -kv[1])[:5]
    assert total < LOCAL_IMPORT_LIMIT, f"{total} function-local imports of amorsyn modules outside cli/ (most: {worst})"


def test_only_report_and_plots_modules_import_matplotlib():
    def imports_matplotlib(path):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and not node.level
                else []
            )
            if any(name.split(".")[0] == "matplotlib" for name in names):
                return True
        return False

    users = [p.relative_to(SRC).as_posix() for p in _modules() if imports_matplotlib(p)]
    assert all(u == "pipeline/report.py" or u.endswith("/plots.py") for u in users), users


def test_command_modules_import_only_argparse_at_module_level():
    from amorsyn.cli.commands import BUILTIN_COMMANDS

    for ref in BUILTIN_COMMANDS.values():
        path = SRC.joinpath(*ref.partition(":")[0].split(".")[1:]).with_suffix(".py")
        top = [n for n in ast.parse(path.read_text()).body if isinstance(n, (ast.Import, ast.ImportFrom))]
        names = {a.name for n in top if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module for n in top if isinstance(n, ast.ImportFrom)}
        assert names <= {"__future__", "argparse"}, f"{path.relative_to(SRC)} imports {sorted(names)}"


def test_config_imports_nothing_from_the_package():
    assert _imported_modules(SRC / "config.py") == set()


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_no_module_outside_the_physics_engines_exceeds_500_lines(path):
    if path.relative_to(SRC).as_posix() in PHYSICS_ENGINES:
        return
    assert len(path.read_text().splitlines()) <= 500


def test_no_private_helper_is_used_across_modules():
    for path in _modules():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("amorsyn")):
                private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
                assert not private, f"{path.relative_to(SRC)} imports private {private} from {node.module}"


TESTED_ELSEWHERE = {
    "__init__.py": "test_metadata.py",  # the version and the lazy exports
    "__main__.py": "test_cli.py",  # python -m amorsyn
    "_version.py": "test_metadata.py",
    "_exports.py": "test_moved.py",  # the packages' lazy names, beside the old paths
    "_moved.py": "test_moved.py",
    "problem/base.py": "test_contract.py",  # the contract, with testing.py's check_problem
    "problem/protocols.py": "test_contract.py",
    "problem/sections.py": "test_report.py",  # the sections a problem's report hands the report
    "data/dataset.py": "test_data.py",
    "data/generation.py": "test_data.py",
    "judge/evaluation.py": "test_evaluate.py",
    "judge/ladder.py": "test_verify.py",  # the rungs, through verified synthesis
    "store/checkpoints.py": "test_runs.py",
    "store/rundir.py": "test_runs.py",
    "store/shipped.py": "test_cli.py",  # shipped models chosen by name
    "progress.py": "test_failures_speak.py",  # progress lines off a terminal, TQDM_DISABLE
    "testing.py": "test_contract.py",
}
"""Core modules whose tests live in a module named for what they test rather than for the file."""

CORE = [p for p in _modules() if LAYERS[p.relative_to(SRC).parts[0].removesuffix(".py")] <= 6]


@pytest.mark.parametrize("path", CORE, ids=lambda p: p.relative_to(SRC).as_posix())
def test_every_core_module_has_its_test_module(path):
    tests = Path(__file__).parent
    rel = path.relative_to(SRC).as_posix()
    if path.name == "__init__.py" and rel != "__init__.py":
        return  # a package's names: tested with its modules
    assert (tests / TESTED_ELSEWHERE.get(rel, f"test_{path.name}")).is_file(), rel
