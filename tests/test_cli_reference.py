"""docs/cli.md is generated from the parser (scripts/cli_reference.py) and must match it."""

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]


def _script():
    spec = importlib.util.spec_from_file_location("cli_reference", ROOT / "scripts" / "cli_reference.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("cli_reference", module)
    spec.loader.exec_module(module)
    return module


def test_cli_reference_is_up_to_date():
    page = (ROOT / "docs" / "cli.md").read_text()
    assert page == _script().render(), (
        "docs/cli.md is stale: run `python scripts/cli_reference.py` and commit docs/cli.md"
    )


def test_every_subcommand_and_flag_is_documented():
    from amorsyn.cli.main import build_parser

    page = (ROOT / "docs" / "cli.md").read_text()
    parser = build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    assert "plan" in sub.choices  # a contributed command is there too
    for name, p in sub.choices.items():
        assert f"## amorsyn {name}\n" in page
        for action in p._actions:
            for flag in action.option_strings:
                if flag not in ("-h", "--help"):
                    assert flag in page, (name, flag)


def test_check_mode_fails_on_a_stale_page(tmp_path, capsys):
    script = _script()
    out = tmp_path / "cli.md"
    out.write_text("# an old page\n")
    assert script.main(["--check", "--output", str(out)]) == 1
    assert "stale" in capsys.readouterr().err
    assert script.main(["--output", str(out)]) == 0
    assert script.main(["--check", "--output", str(out)]) == 0
    assert out.read_text() == (ROOT / "docs" / "cli.md").read_text()
