"""The Python code blocks of the README and of the documentation pages run as written (one namespace per page)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", ROOT / "docs" / "index.md", ROOT / "docs" / "concepts.md",
         *sorted((ROOT / "docs" / "tutorials").glob("*.md"))]


def _blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)


def test_readme_and_getting_started_have_a_quick_start():
    for page in PAGES[:2]:
        assert any("tq.solve(" in block for block in _blocks(page)), f"{page.name} has no quick start"


@pytest.mark.parametrize("page", PAGES, ids=[p.relative_to(ROOT).as_posix() for p in PAGES])
def test_python_blocks_run(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = {"__name__": "__docs__"}
    for block in _blocks(page):
        exec(compile(block, str(page), "exec"), namespace)
