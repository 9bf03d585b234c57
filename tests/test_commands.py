"""The command hook (third-party subcommands and calibrations by entry point) and the CLI's light start."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from amorsyn.cli.commands import BUILTIN_COMMANDS, Command, load_command
from amorsyn.cli.main import main

PLUGIN = """
class Hello:
    name = "hello"
    help = "greet someone"

    def add_arguments(self, parser):
        parser.add_argument("--who", default="world")

    def run(self, args):
        print(f"hello {args.who}")
        return 0


class Grumble(Hello):
    name = "grumble"

    def run(self, args):
        raise ValueError("no such greeting\\nsecond line")


def calibrate_ballistic(problem, measurements, out):
    out.write_text(measurements.read_text())
    return {"problem": problem.name, "speed": problem.speed}
"""

ENTRY_POINTS = """
[amorsyn.commands]
hello = hello_plugin:Hello
grumble = hello_plugin:Grumble
train = hello_plugin:Hello
hi = hello_plugin:Hello
broken = no_such_module:Thing

[amorsyn.calibrations]
ballistic = hello_plugin:calibrate_ballistic
"""


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    """A directory holding an installed-looking package that contributes commands and a calibration."""
    site = tmp_path_factory.mktemp("site")
    (site / "hello_plugin.py").write_text(PLUGIN)
    info = site / "hello_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hello-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return site


def amorsyn(*argv, site=None):
    env = dict(os.environ)
    if site is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "amorsyn", *map(str, argv)], capture_output=True, text=True, env=env, timeout=120
    )


def test_a_third_party_command_is_listed_and_runs(plugin):
    out = amorsyn("--help", site=plugin)
    assert out.returncode == 0 and "hello" in out.stdout and "greet someone" in out.stdout
    assert "plan" in out.stdout
    out = amorsyn("hello", "--who", "you", site=plugin)
    assert out.returncode == 0 and out.stdout == "hello you\n"


def test_bad_contributions_are_left_out_with_a_warning_each(plugin):
    out = amorsyn("hello", site=plugin)
    warnings = out.stderr.strip().splitlines()
    assert len(warnings) == 3 and all(w.startswith("amorsyn: warning: command ") for w in warnings)
    assert any("'train'" in w and "taken" in w for w in warnings)
    assert any("'hi'" in w and "names itself 'hello'" in w for w in warnings)
    assert any("'broken'" in w and "no_such_module" in w for w in warnings)
    out = amorsyn("train", site=plugin)  # still the core's train
    assert out.returncode == 2 and "--method" in out.stderr


def test_a_command_error_is_one_line_and_exit_status_2(plugin):
    out = amorsyn("grumble", site=plugin)
    assert out.returncode == 2 and out.stderr.strip().splitlines()[-1] == "amorsyn grumble: error: no such greeting"
    assert "Traceback" not in out.stderr


def test_a_calibration_registered_by_entry_point(plugin, tmp_path):
    (tmp_path / "m.txt").write_text("measured\n")
    out = amorsyn(
        "calibrate", "ballistic", "--measurements", tmp_path / "m.txt", "--out", tmp_path / "o.txt", site=plugin
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout) == {"problem": "ballistic", "speed": 10.0}
    assert (tmp_path / "o.txt").read_text() == "measured\n"


def test_calibrate_a_problem_that_implements_the_protocol(capsys, tmp_path):
    (tmp_path / "d.txt").write_text("10.0\n10.4\n")
    code = main(
        [
            "calibrate",
            "toy_problems:CalibratedBallistic",
            "--measurements",
            str(tmp_path / "d.txt"),
            "--out",
            str(tmp_path / "o.json"),
        ]
    )
    out, err = capsys.readouterr()
    assert code == 0, err
    assert json.loads(out)["n"] == 2 and json.loads((tmp_path / "o.json").read_text())["speed"] > 9


def test_a_problem_without_calibration_gives_one_line_error(capsys, tmp_path):
    (tmp_path / "m.csv").write_text("1\n")
    code = main(["calibrate", "ballistic", "--measurements", str(tmp_path / "m.csv"), "--out", str(tmp_path / "o")])
    _, err = capsys.readouterr()
    assert code == 2 and err == "amorsyn calibrate: error: problem 'ballistic' has no calibration procedure\n"


def test_builtin_commands_meet_the_protocol():
    for name, ref in BUILTIN_COMMANDS.items():
        assert isinstance(load_command(name, ref), Command)


@pytest.mark.parametrize("argv", [["--help"], ["problems"], ["train"], ["plan"], ["calibrate"], ["bogus"]])
def test_help_listing_and_usage_errors_import_neither_numpy_nor_torch(argv):
    code = textwrap.dedent(f"""
        import sys
        from amorsyn.cli import main
        try:
            main({argv!r})
        except SystemExit:
            pass
        heavy = sorted(m for m in ("numpy", "torch", "scipy", "matplotlib") if m in sys.modules)
        print("heavy:" + ",".join(heavy), file=sys.stderr)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stderr.strip().splitlines()[-1] == "heavy:", out.stderr


def test_the_guide_names_the_hooks_as_they_are():
    from pathlib import Path

    import amorsyn.cli.commands as commands
    from amorsyn.applications.printing import command
    from amorsyn.problem.protocols import Calibratable  # noqa: F401 - named in the guide

    guide = (Path(__file__).parents[1] / "docs" / "adding-a-problem.md").read_text()
    for name in ("Command", "CALIBRATIONS", "add_problem_options", "problem_from_args"):
        assert name in guide and hasattr(commands, name)
    assert f'"{commands.COMMAND_GROUP}"' in guide and f'"{commands.CALIBRATION_GROUP}"' in guide
    assert "PlanCommand" in guide and hasattr(command, "PlanCommand")
