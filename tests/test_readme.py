"""The README's Python example runs, at smoke size, so the entry page cannot rot.

The test takes the README's one ```python block and runs it in a temporary directory after
shrinking it with the substitutions in ``SMOKE`` (each must match exactly once, so a changed
example fails here instead of silently running at full size):

* the sample count of ``generate(problem, 2400, ...)`` -> 300,
* the split ``(2000, 200, 200)`` -> ``(240, 30, 30)``,
* every ``epochs=N`` -> ``epochs=2``.

The README also keeps what CI and the other tests read from it: the demo and test commands
between their HTML comment markers.
"""

import re
from pathlib import Path

README = Path(__file__).parents[1] / "README.md"

SMOKE = [
    (r"generate\(problem, \d+,", "generate(problem, 300,"),
    (r"\.split\(\(\d+, \d+, \d+\)\)", ".split((240, 30, 30))"),
    (r"epochs=\d+", "epochs=2"),
]


def readme_example() -> str:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1, "the README should hold exactly one Python example"
    return blocks[0]


def smoke_size(code: str) -> str:
    for pattern, replacement in SMOKE:
        assert re.search(pattern, code), f"the README example no longer matches {pattern!r}"
        code = re.sub(pattern, replacement, code)
    return code


def test_readme_example_is_short():
    assert len(readme_example().strip().splitlines()) <= 12


def test_readme_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(smoke_size(readme_example()), str(README), "exec"), {"__name__": "readme_example"})
    out = capsys.readouterr().out
    assert "mean_abs_error" in out
    assert (tmp_path / "data").is_dir()


def test_readme_keeps_the_commands_ci_reads():
    text = README.read_text()
    assert len(text.encode()) <= 8192
    assert "amorsyn demo" in text
    for name in ("demo-command", "test-command"):
        block = re.search(rf"<!-- {name} -->\n```bash\n(.+?)\n```\n<!-- /{name} -->", text, flags=re.S)
        assert block, f"README lost its {name} block"
        assert "torch==2.13.0" in block.group(1)
