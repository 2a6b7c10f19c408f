"""The documentation builds with ``mkdocs build --strict`` and holds what it promises.

One strict build (Material, mkdocstrings) into a temporary directory: any warning fails it,
among them a broken link between pages, a cross-reference to an object the API reference does
not render, or a docstring that mkdocstrings cannot parse.
"""

from __future__ import annotations

import html
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import oisac.control.safety
import oisac.link.receiver

ROOT = Path(__file__).resolve().parent.parent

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
