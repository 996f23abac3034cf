"""The code examples of the documentation run as written.

A page of ``docs/`` whose front matter says ``docs_examples: run`` has its ```` ```python ````
blocks executed in order, in one namespace per page, in a temporary working folder that is
also on ``sys.path`` (``docs_examples: run-from-root``: in the repository's root, for the
examples that read ``tests/data``). A block whose first line is ``# file: NAME.py`` is not
executed: it is written to that file in the temporary folder (a module the page's later
blocks import, e.g. a user's controller factory). Every ```` ```toml ```` block of such a page
that starts with ``name =`` is a whole network file and must read as one. ANDES is a test
dependency: the ANDES page's examples run too.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
FENCE = re.compile(r"^```(\w+)[^\n]*\n(.*?)^```\s*$", re.MULTILINE | re.DOTALL)
FRONT_MATTER = re.compile(r"\A---\n(.*?)\n---\n", re.DOTALL)
FILE_LINE = re.compile(r"\A# file: ([A-Za-z_][A-Za-z0-9_]*\.py)\n")


def mode(page: Path) -> str | None:
    """``"run"``, ``"run-from-root"`` or None: the page's ``docs_examples`` front matter."""
    front = FRONT_MATTER.match(page.read_text())
    found = front and re.search(r"^docs_examples:\s*(run|run-from-root)\s*$", front.group(1), re.MULTILINE)
    return found.group(1) if found else None


def runnable_pages() -> list[Path]:
    """The pages marked ``docs_examples: run`` or ``run-from-root``."""
    return [page for page in sorted(DOCS.rglob("*.md")) if mode(page)]


def blocks(page: Path, language: str) -> list[str]:
    """The fenced code blocks of ``language`` in the page, in order."""
    return [body for lang, body in FENCE.findall(page.read_text()) if lang == language]


PAGES = runnable_pages()


def test_pages_are_marked():
    """The guide's runnable pages are found (a renamed marker would silently run nothing)."""
    names = {p.relative_to(DOCS).as_posix() for p in PAGES}
    assert {"quickstart.md", "benchmark.md", "guide/network.md", "guide/controllers.md"} <= names
    assert all(blocks(p, "python") for p in PAGES)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_python_examples_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT if mode(page) == "run-from-root" else tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    namespace: dict = {"__name__": "__docs__"}
    written = []
    try:
        for k, code in enumerate(blocks(page, "python"), start=1):
            match = FILE_LINE.match(code)
            if match:
                (tmp_path / match.group(1)).write_text(code)
                written.append(match.group(1)[:-3])
                continue
            exec(compile(code, f"{page.relative_to(DOCS)}[python block {k}]", "exec"), namespace)
    finally:
        for module in written:
            sys.modules.pop(module, None)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(DOCS).as_posix())
def test_toml_examples_read(page):
    from pnsmpc.network.netfile import network_from_text

    for k, text in enumerate(blocks(page, "toml"), start=1):
        if text.startswith("name ="):
            network_from_text(text, f"{page.relative_to(DOCS)}[toml block {k}]")
