"""The package's layers point one way, and its modules stay small enough to read."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).parents[1] / "src" / "amorsyn"

ORCHESTRATION = {
    "pipeline",
    "train",
    "refine",
    "evaluate",
    "report",
    "candidates",
    "ensemble",
    "methods",
    "cli",
    "cli_models",
    "commands",
    "applications",
}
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
    assert all(u == "report.py" or u.endswith("/plots.py") for u in users), users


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
    "cli_models.py": "test_cli.py",  # train, evaluate, simulate, synthesize through the command line
    "ladder.py": "test_verify.py",  # the rungs, through verified synthesis
    "problem.py": "test_contract.py",  # the contract, with testing.py's check_problem
    "progress.py": "test_failures_speak.py",  # progress lines off a terminal, TQDM_DISABLE
    "sections.py": "test_report.py",  # the sections a problem's report hands the report
    "testing.py": "test_contract.py",
}
"""Core modules whose tests live in a module named for what they test rather than for the file."""


@pytest.mark.parametrize("path", sorted(SRC.glob("*.py")), ids=lambda p: p.name)
def test_every_core_module_has_its_test_module(path):
    tests = Path(__file__).parent
    assert (tests / TESTED_ELSEWHERE.get(path.name, f"test_{path.name}")).is_file(), path.name
