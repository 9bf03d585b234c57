"""The documentation site builds with `mkdocs build --strict`: every page of the nav exists, no
link or anchor is broken, and every docstring mkdocstrings renders parses. The built site loads
nothing from elsewhere (its equations are typeset by the KaTeX bundled in docs/vendor/katex), and
in a real browser the equations typeset, and no page throws when KaTeX is missing."""

import functools
import http.server
import importlib.util
import logging
import os
import re
import subprocess
import sys
import threading
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import urlparse

import pytest

ROOT = Path(__file__).parents[1]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _hooks():
    return _load("mkdocs_hooks", ROOT / "scripts" / "mkdocs_hooks.py")


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site, built once per module with ``mkdocs build --strict``."""
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        if importlib.util.find_spec(module.split(".")[0]) is None or importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed: pip install -e '.[docs]' to build the documentation site")
    out = tmp_path_factory.mktemp("docs") / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mkdocs",
            "build",
            "--strict",
            "--config-file",
            str(ROOT / "mkdocs.yml"),
            "--site-dir",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    problems = [line for line in result.stderr.splitlines() if line.startswith(("WARNING", "ERROR"))]
    assert result.returncode == 0, "mkdocs build --strict failed:\n" + "\n".join(problems or [result.stderr[-3000:]])
    return out


def test_site_builds_strict(site):
    assert (site / "index.html").is_file()
    assert (site / "api" / "problem" / "index.html").is_file()


class _Assets(HTMLParser):
    """The scripts and stylesheets a page loads."""

    def __init__(self):
        super().__init__()
        self.found: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "script" and a.get("src"):
            self.found.append(a["src"])
        if tag == "link" and "stylesheet" in (a.get("rel") or "").split() and a.get("href"):
            self.found.append(a["href"])


def _external(url: str) -> bool:
    return bool(urlparse(url).scheme in ("http", "https") or url.startswith("//"))


def test_the_site_loads_no_script_or_stylesheet_from_elsewhere(site):
    pages = sorted(site.rglob("*.html"))
    assert len(pages) > 20
    loaded = set()
    for page in pages:
        parser = _Assets()
        parser.feed(page.read_text())
        external = [url for url in parser.found if _external(url)]
        assert not external, f"{page.relative_to(site)} loads {external}"
        loaded.update(parser.found)
    assert any(url.endswith("vendor/katex/katex.min.js") for url in loaded)
    assert any(url.endswith("vendor/katex/katex.min.css") for url in loaded)
    for css in site.rglob("*.css"):
        remote = [u for u in re.findall(r"url\(\s*['\"]?([^'\")]+)", css.read_text()) if _external(u)]
        assert not remote, f"{css.relative_to(site)} loads {remote}"


def test_katex_s_fonts_are_bundled(site):
    """The stylesheet names each font first as woff2; every one of those is in the site."""
    css = site / "vendor" / "katex" / "katex.min.css"
    fonts = re.findall(r"url\((fonts/[^)]+\.woff2)\)", css.read_text())
    assert len(fonts) >= 15
    missing = [f for f in fonts if not (css.parent / f).is_file()]
    assert not missing, f"KaTeX fonts not bundled: {missing}"


def test_mkdocs_yml_names_no_remote_asset():
    text = (ROOT / "mkdocs.yml").read_text()
    for key in ("extra_javascript", "extra_css"):
        block = re.search(rf"^{key}:\n((?:  - .*\n)+)", text, re.M)
        assert block, f"mkdocs.yml has no {key} list"
        assert not [line for line in block.group(1).splitlines() if "//" in line], block.group(1)


@pytest.fixture(scope="module")
def served(site):
    """The built site over HTTP on a free loopback port (the way a reader's browser gets it)."""
    handler = functools.partial(_QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    thread.join(timeout=10)
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):
        pass


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (the test extra)")
    pages = _load("studio_pages_for_docs", ROOT / "tests" / "applications" / "studio_pages.py")
    with sync_api.sync_playwright() as p:
        b = pages.launch(p)
        yield b
        b.close()


def _open(browser, url: str, block_katex: bool = False):
    """``url`` in a fresh context: (page, context, JavaScript errors, hosts other than loopback asked)."""
    context = browser.new_context()
    page = context.new_page()
    errors: list[str] = []
    elsewhere: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))

    def route(r):
        host = urlparse(r.request.url).hostname
        if r.request.url.startswith(("http:", "https:")) and host != "127.0.0.1":
            elsewhere.append(r.request.url)
            return r.abort()
        if block_katex and "/vendor/katex/" in r.request.url:
            return r.abort()
        return r.continue_()

    page.route("**/*", route)
    page.goto(url, wait_until="load")
    return page, context, errors, elsewhere


def test_equations_typeset_in_a_browser(browser, served):
    page, context, errors, elsewhere = _open(browser, f"{served}/concepts/")
    try:
        page.wait_for_function(
            "document.querySelectorAll('.arithmatex').length > 0 && "
            "document.querySelectorAll('.arithmatex').length === document.querySelectorAll('.arithmatex .katex').length"
        )
        counts = page.evaluate(
            """() => ({
                math: document.querySelectorAll('.arithmatex').length,
                display: document.querySelectorAll('div.arithmatex .katex-display').length,
                divs: document.querySelectorAll('div.arithmatex').length,
                faults: document.querySelectorAll('.katex-error').length,
                raw: [...document.querySelectorAll('.arithmatex')].filter(e => e.innerText.includes('\\\\')).length,
            })"""
        )
        page.wait_for_function("document.fonts.status === 'loaded'")
        fonts = page.evaluate("[...document.fonts].filter(f => f.family.startsWith('KaTeX') && f.status === 'loaded')")
    finally:
        context.close()
    assert counts["math"] >= 20 and counts["display"] == counts["divs"] > 0, counts
    assert counts["faults"] == 0 and counts["raw"] == 0, counts
    assert len(fonts) >= 1, "no KaTeX font loaded"
    assert not errors, f"JavaScript errors: {errors}"
    assert not elsewhere, f"the page asked other hosts for {elsewhere}"


@pytest.mark.parametrize("path", ["/", "/concepts/", "/problems/ballistic/"])
def test_no_page_throws_without_katex(browser, served, path):
    page, context, errors, _ = _open(browser, served + path, block_katex=True)
    try:
        page.wait_for_load_state("networkidle")
        tex = page.evaluate("[...document.querySelectorAll('.arithmatex')].map(e => e.textContent).join(' ')")
    finally:
        context.close()
    assert not errors, f"JavaScript errors without KaTeX on {path}: {errors}"
    if path == "/concepts/":
        assert "\\theta" in tex, "without KaTeX the equations should stay readable as TeX"


def test_links_to_repository_files(tmp_path, caplog):
    """Guides link to files beside docs/: an existing one becomes its text (or a link into the
    repository browser), a missing one is a warning, which fails the strict build."""
    hooks = _hooks()
    docs = ROOT / "docs"
    text = "see [`examples/two_link_arm.py`](../examples/two_link_arm.py) and [the concepts](concepts.md)\n"
    assert hooks.repository_links(text, docs, docs, ROOT, None, "page.md") == (
        "see `examples/two_link_arm.py` and [the concepts](concepts.md)\n"
    )
    linked = hooks.repository_links(text, docs, docs, ROOT, "https://example.org/amorsyn", "page.md")
    assert "(https://example.org/amorsyn/blob/main/examples/two_link_arm.py)" in linked
    fenced = "```\n[x](../nowhere.py)\n```\n"
    assert hooks.repository_links(fenced, docs, docs, ROOT, None, "page.md") == fenced
    with caplog.at_level(logging.WARNING):
        hooks.repository_links("[x](../nowhere.py)\n", docs, docs, ROOT, None, "page.md")
    assert "nowhere.py" in caplog.text


def test_the_site_shows_the_version_and_the_changelog(site):
    hooks = _hooks()
    version = hooks.version(ROOT)
    assert f'__version__ = "{version}"' in (ROOT / "src" / "amorsyn" / "_version.py").read_text()
    assert f"amorsyn {version}" in (site / "index.html").read_text()
    changelog = (site / "changelog" / "index.html").read_text()
    assert "Unreleased" in changelog and f"[{version}]" in changelog
    assert "changelog/" in (site / "index.html").read_text()


def test_each_reader_has_an_entry_point_on_the_home_page():
    home = (ROOT / "docs" / "index.md").read_text()
    for page in (
        "adding-a-problem.md",
        "tutorials/fiber-printing.md",
        "studio.md",
        "architecture.md",
        "reproducing.md",
        "changelog.md",
    ):
        assert f"]({page}" in home, page


def test_committed_figures_are_copied_into_the_site(site, tmp_path):
    hooks = _hooks()
    docs = ROOT / "docs"
    page_dir = docs / "problems"
    text = "![f](../../results/ballistic-quick/figures/goal_to_design.png)\n```\n![x](../../nowhere.png)\n```\n"
    assert hooks.outside_images(text, page_dir, docs, ROOT) == [
        ROOT / "results" / "ballistic-quick" / "figures" / "goal_to_design.png"
    ]
    assert hooks.copied_images(text, page_dir, docs, ROOT, "p.md").startswith(
        "![f](../repository/results/ballistic-quick/figures/goal_to_design.png)"
    )
    for problem in ("ballistic", "soft-robot", "extruder-path"):
        html = (site / "problems" / problem / "index.html").read_text()
        images = re.findall(r'<img[^>]*src="([^"]+)"', html)
        assert images, f"the {problem} page shows no figure"
        for src in images:
            assert (site / "problems" / problem / src).resolve().is_file(), src


def test_parameter_tables_follow_the_constructors(caplog):
    hooks = _hooks()
    table = hooks.parameter_table("amorsyn.problems.ballistic.Ballistic", "", ROOT, "p.md")
    rows = {line.split("|")[1].strip(): line for line in table.splitlines()[2:]}
    assert list(rows) == ["`reg_weight`", "`speed`", "`gravity`", "`simulator`", "`drag`"]
    assert "`10.0`" in rows["`speed`"] and "launch speed in m/s" in rows["`speed`"]
    with caplog.at_level(logging.WARNING):
        hooks.parameter_table("amorsyn.adapters.engibench.problem.Beams2D", "nonsense: x\n", ROOT, "p.md")
    assert "'max_iter' is described nowhere" in caplog.text
    assert "describes 'nonsense'" in caplog.text


def test_problem_pages_are_reference_sized():
    """A problem page holds its definition, presets, a figure, one table and how to reproduce;
    the history of its measurements is in docs/notes/, which it links to."""
    for page in ("ballistic", "soft-robot", "extruder-path", "engibench"):
        text = (ROOT / "docs" / "problems" / f"{page}.md").read_text()
        assert len(text.split()) <= 1600, f"{page}.md has {len(text.split())} words"
        assert f"../notes/{page}.md" in text
        assert "![" in text, f"{page}.md shows no figure"
        commit = re.search(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b", text)
        assert not commit, f"{page}.md names a commit ({commit[0]}): history belongs in docs/notes/"


def test_every_changelog_entry_is_one_line():
    text = (ROOT / "CHANGELOG.md").read_text()
    continued = [line for line in text.splitlines() if line.startswith((" ", "\t")) and line.strip()]
    assert not continued, f"CHANGELOG.md entries run over several lines: {continued[:3]}"
    assert text.count("\n- ") > 50
