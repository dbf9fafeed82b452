"""Smoke test of the benchmark entry point: it runs and prints valid JSON with the documented keys.

No timing is asserted (the numbers depend on the machine and its load).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import sys
from pathlib import Path

import pytest

pytest.importorskip("daqp")
ROOT = str(Path(__file__).resolve().parents[1])  # benchmarks/ lives beside taskqp/ in the source tree
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

from benchmarks.run import main  # noqa: E402

CASE_KEYS = {"case", "library", "method", "backend", "obstacles", "median_us", "p90_us"}
RATIO_KEYS = {"pink_over_taskqp_a", "mink_over_taskqp_a", "mink_over_taskqp_b20", "taskqp_over_floor_a"}


@pytest.fixture(scope="module")
def report() -> tuple[int, dict]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["--quick", "--json", "--steps", "20", "--warmup", "3", "--rounds", "2"])
    return code, json.loads(out.getvalue())


def test_runs_and_prints_json(report: tuple[int, dict]) -> None:
    code, data = report
    assert code == 0
    assert set(data) == {"versions", "cases", "ratios"}


def test_case_entries_have_the_documented_fields(report: tuple[int, dict]) -> None:
    _, data = report
    assert data["cases"]
    for case in data["cases"]:
        assert set(case) == CASE_KEYS
        assert case["median_us"] > 0 and case["p90_us"] >= case["median_us"]
        assert isinstance(case["obstacles"], int)
    libraries = {c["library"] for c in data["cases"]}
    assert {"taskqp", "native"} <= libraries
    assert {c["case"] for c in data["cases"] if c["library"] == "taskqp"} >= {"a", "b", "c", "f"}


def test_ratios_and_versions(report: tuple[int, dict]) -> None:
    _, data = report
    assert set(data["ratios"]) >= RATIO_KEYS
    assert data["ratios"]["taskqp_over_floor_a"] is not None and math.isfinite(data["ratios"]["taskqp_over_floor_a"])
    peers = {c["library"] for c in data["cases"]}
    for key, lib in (("pink_over_taskqp_a", "pink"), ("mink_over_taskqp_a", "mink"), ("mink_over_taskqp_b20", "mink")):
        value = data["ratios"][key]
        assert (value is not None and value > 0) if lib in peers else value is None
    for name in ("taskqp", "pinocchio", "coal", "daqp", "proxsuite", "mink", "pink", "mujoco", "numpy", "cpu"):
        assert name in data["versions"]
