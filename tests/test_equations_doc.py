"""docs/equations.md cannot go stale: every taskqp name in its tables imports, every method name is a method
of ``tq.solve``, and the docstring of every function it lists cites one of the row's equations as
``eq. (N)`` or ``eq. (N)–(M)`` (the convention that makes ``grep -rn "eq. (N)" taskqp/`` find the code)."""

from __future__ import annotations

import importlib
import inspect
import re
from pathlib import Path

import pytest

import taskqp as tq

PAGE = Path(__file__).resolve().parents[1] / "docs" / "equations.md"
ROW = re.compile(r"^\| (\(\d+\)[^|]*) \| [^|]* \| ([^|]*) \|$")
NUMBER_RANGE = re.compile(r"\((\d+)\)(?:\s*[–-]\s*\((\d+)\))?")
CITATION = re.compile(r"eq\. \((\d+)\)(?:\s*[–-]\s*\((\d+)\))?")  # eq. (N) or the range eq. (N)–(M)
DOTTED = re.compile(r"^[a-z_][a-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)+$")


def _rows() -> list[tuple[set[int], list[str]]]:
    """(equation numbers, backticked names of the 'in taskqp' column) per table row of the page."""
    rows = []
    for line in PAGE.read_text(encoding="utf-8").splitlines():
        match = ROW.match(line.strip())
        if match is None:
            continue
        numbers: set[int] = set()
        for first, last in NUMBER_RANGE.findall(match.group(1)):
            numbers.update(range(int(first), int(last or first) + 1))
        rows.append((numbers, re.findall(r"`([^`]+)`", match.group(2))))
    return rows


def _resolve(dotted: str) -> object:
    """``taskqp.<dotted>``: the longest importable module prefix, then attributes."""
    parts = dotted.split(".")
    for split in range(len(parts) - 1, 0, -1):
        try:
            obj: object = importlib.import_module("taskqp." + ".".join(parts[:split]))
        except ModuleNotFoundError:
            continue
        for name in parts[split:]:
            obj = getattr(obj, name)
        return obj
    raise ModuleNotFoundError(f"no taskqp module in {dotted!r}")


ROWS = _rows()
NAMES = sorted({(name, frozenset(numbers)) for numbers, names in ROWS for name in names if DOTTED.match(name)})


def test_the_page_has_tables_with_taskqp_names():
    assert len(ROWS) >= 20
    assert all(any(DOTTED.match(name) for name in names) for _, names in ROWS), "a row names no taskqp function"
    assert set().union(*(numbers for numbers, _ in ROWS)) >= {4, 10, 11, 14, 15, 18, 20, 28, 38, 40, 44, 53}


@pytest.mark.parametrize(("name", "numbers"), NAMES, ids=[name for name, _ in NAMES])
def test_every_listed_name_exists_and_cites_its_equation(name, numbers):
    obj = _resolve(name)
    doc = inspect.getdoc(obj) or ""
    cited = {n for first, last in CITATION.findall(doc) for n in range(int(first), int(last or first) + 1)}
    assert cited & numbers, f"the docstring of taskqp.{name} cites none of eq. {sorted(numbers)} as 'eq. (N)'"


def test_every_quoted_method_is_a_method_of_solve():
    quoted = {name.strip('"') for _, names in ROWS for name in names if name.startswith('"')}
    assert quoted and quoted <= set(tq.METHODS)
