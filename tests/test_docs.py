"""The documentation builds with ``mkdocs build --strict`` and holds what it promises.

One strict build (Material, mkdocstrings) into a temporary directory: any warning fails it,
among them a broken link between pages, a cross-reference to an object the API reference does
not render, or a docstring that mkdocstrings cannot parse.
"""

from __future__ import annotations

import html
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

import oisac.control.safety
import oisac.link.receiver

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def _load_hook() -> ModuleType:
    """The docs' MkDocs hook (``docs/_ext/readme_include.py``), which is not a package module."""
    spec = importlib.util.spec_from_file_location("readme_include", DOCS / "_ext" / "readme_include.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


readme_include = _load_hook()

PAGES = [
    "index.html",
    "getting-started/index.html",
    "link/index.html",
    "follower/index.html",
    "robots/index.html",
    "experiments/index.html",
    "security/index.html",
    "api/index.html",
    "api/link/index.html",
    "api/sensing/index.html",
    "api/estimation/index.html",
    "api/control/index.html",
    "api/sim/index.html",
    "api/experiments/index.html",
]


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    return out


def _text(page: Path) -> str:
    """The page's visible text, tags stripped, whitespace collapsed."""
    raw = re.sub(r"<[^>]+>", " ", page.read_text(encoding="utf-8"))
    return " ".join(html.unescape(raw).split())


def _first_sentence(doc: str | None) -> str:
    assert doc
    line = doc.strip().splitlines()[0]
    return " ".join(line.replace("``", "").split())


def test_every_page_is_built(site: Path) -> None:
    missing = [page for page in PAGES if not (site / page).is_file()]
    assert not missing


def test_api_reference_renders_docstrings(site: Path) -> None:
    control = _text(site / "api/control/index.html")
    assert _first_sentence(oisac.control.safety.__doc__) in control
    assert _first_sentence(oisac.control.safety.SafetyFilter.__doc__) in control
    assert "c_max = decel * (sqrt(tau^2 + 2 (d - min_distance) / decel) - tau)" in control
    link = _text(site / "api/link/index.html")
    assert _first_sentence(oisac.link.receiver.Receiver.__doc__) in link


def test_sphinx_roles_become_links(site: Path) -> None:
    """Docstrings name objects with Sphinx roles; the docs show links or code, never the role."""
    for page in sorted(site.glob("api/**/*.html")):
        text = _text(page)
        assert not re.search(r":(mod|class|meth|func|attr|data|exc):", text), page
    control = (site / "api/control/index.html").read_text(encoding="utf-8")
    assert 'href="#oisac.control.config.FollowerConfig.for_kind"' in control


def test_getting_started_has_the_readme_commands(site: Path) -> None:
    """The README's two first-screen commands, as the getting-started page gives them."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```bash\n(.*?)```", readme, re.DOTALL)
    assert block
    commands = [line.split("#")[0].strip() for line in block[1].splitlines() if line.strip()]
    assert len(commands) == 2
    page = _text(site / "getting-started/index.html")
    for command in commands:
        assert command in page


def test_nothing_is_fetched_from_the_network(site: Path) -> None:
    """No web fonts or scripts from a CDN: the site works offline, as the build does."""
    for page in PAGES:
        raw = (site / page).read_text(encoding="utf-8")
        assert not re.search(r"<(link|script)[^>]+(href|src)=\"https?://", raw), page


def test_pages_carry_the_readme_text(site: Path) -> None:
    """Included parts arrive whole: the README's measured tables are on the pages."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    link = _text(site / "link/index.html")
    for row in ("paper's Table I", "paper's Table II", "oisac tracked", "packet loss, this receiver"):
        assert row in readme and row in link
    assert "Braking distance" in _text(site / "experiments/index.html")
    assert "What remains open" in _text(site / "security/index.html")
    assert "roslaunch oisac follower.launch" in _text(site / "robots/index.html")


def test_readme_directive_that_matches_nothing_is_an_error() -> None:
    lines = ["# Title", "", "## Part", "text", "### Sub", "more", "## Next", "after"]
    assert readme_include.extract(lines, 'heading="Part" shift=-1') == "# Part\ntext\n## Sub\nmore"
    assert readme_include.extract(lines, 'heading="Part" from="more"') == "more"
    assert readme_include.extract(lines, 'heading="Part" drop_heading to="### Sub"') == "text"
    linked = ["## Part", "[bench](benchmarks/RESULTS.md), [paper](https://arxiv.org/abs/2306.10584)"]
    assert readme_include.extract(linked, 'heading="Part" drop_heading') == (
        "bench (`benchmarks/RESULTS.md`), [paper](https://arxiv.org/abs/2306.10584)"
    )
    for args in ('heading="Gone"', 'heading="Part" from="nowhere"', 'heading="Part" bogus=1'):
        with pytest.raises(Exception, match="readme directive"):
            readme_include.extract(lines, args)


def _own_text(page: Path) -> str:
    """A page's hand-written text: the README parts it includes left out."""
    return str(readme_include.DIRECTIVE.sub("", page.read_text(encoding="utf-8")))


def test_no_number_on_the_pages_is_made_up() -> None:
    """Every number written on a page (not included from the README) is in the README or the code.

    The pages' own text summarises the README and the docstrings; a number that is in neither
    is invented, or went stale when the README was updated.
    """
    sources = [(ROOT / "README.md").read_text(encoding="utf-8")]
    sources += [path.read_text(encoding="utf-8") for path in (ROOT / "src" / "oisac").rglob("*.py")]
    known = set()
    for text in sources:
        known.update(re.findall(r"\d+(?:\.\d+)?", text))
    unknown = {}
    for page in sorted(DOCS.rglob("*.md")):
        numbers = set(re.findall(r"\d+(?:\.\d+)?", _own_text(page))) - known
        if numbers:
            unknown[page.name] = sorted(numbers)
    assert not unknown
