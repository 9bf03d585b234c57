"""The package's layers point one way, and its modules stay small enough to read."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).parents[1] / "src" / "amorsyn"

ORCHESTRATION = {"pipeline", "train", "refine", "evaluate", "report", "candidates", "ensemble", "methods", "cli"}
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


@pytest.mark.parametrize("path", _modules("problems"), ids=lambda p: str(p.relative_to(SRC)))
def test_problem_modules_import_no_layer_above_them(path):
    above = {m for m in _imported_modules(path) if m.split(".")[1] in ORCHESTRATION}
    assert not above, f"{path.relative_to(SRC)} imports {sorted(above)}"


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
