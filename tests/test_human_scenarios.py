"""Sections 4.5 and 5.3: a tracked human arm approaches the LWR (tool held) and the two LWRs holding a plate.

"hqp" runs with AccelerationLimits at the LWR's a_max: its claims hold with commands a real arm can follow."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from taskqp.cli import main
from taskqp.robot import load_robot
from taskqp.scenarios import get_scenario

TOOL_TOLERANCE = 1e-3         # m, tool position error while the human is farther than d_m from the tool
PLATE_TILT_DEG = 2.0          # deg, plate normal from the vertical
RELATIVE_POSITION = 1e-3      # m, right hand's position in the left hand's frame
RELATIVE_ROTATION_DEG = 0.5   # deg, right hand's orientation in the left hand's frame


@pytest.fixture(scope="module")
def lwr_runs():
    scenario = get_scenario("lwr-human")
    return scenario, {m: scenario.run(m, progress=False) for m in ("ap", "hqp")}


@pytest.fixture(scope="module")
def plate_runs():
    scenario = get_scenario("dual-lwr-plate")
    return scenario, {m: scenario.run(m, progress=False) for m in ("pwdls", "hqp")}


def test_lwr_human_calibration_is_part_of_the_run() -> None:
    scenario = get_scenario("lwr-human")
    params = scenario.params()
    assert params["calibration_rms"] < 3 * scenario.calibration_noise
    assert params["calibration_rotation_error_deg"] < 1.0
    assert len(scenario.calibration_targets) >= 4
    json.dumps(params)


@pytest.mark.parametrize("method", ["ap", "hqp"])
def test_lwr_human_tool_holds_while_the_human_avoids_the_elbow(lwr_runs, method: str) -> None:
    scenario, runs = lwr_runs
    log = runs[method]
    far = log.info["human_tool_distance"] > scenario.d_m
    assert far.all(), "the human reaches for the elbow, never for the tool"
    assert log.tracking_error[far].max() <= TOOL_TOLERANCE
    assert log.min_distance.min() < scenario.d_m, "the human comes inside d_m: the avoidance acts"
    if method == "hqp":
        assert set(log.status) == {"ok"}
    else:  # AP (23) moves the elbow away at α_v v_o, slower than the human approaches: that is reported
        inside = log.min_distance < scenario.d_m
        assert {s for s, near in zip(log.status, inside, strict=True) if not near} == {"ok"}
        assert "unprotected" in set(log.status)
    assert log.info["frames_skipped"] == 0 and log.info["frames_accepted"] >= scenario.duration * scenario.sensor_rate
    assert np.ptp(log.q, axis=0).max() > 0.3, "the arm changes its pose (self-motion, rad) to keep away"
    assert log.reached_goal, "and the tool is back on its place at the end"


def test_lwr_human_hqp_keeps_every_link_beyond_d_s(lwr_runs) -> None:
    scenario, runs = lwr_runs
    assert runs["hqp"].min_distance.min() >= scenario.d_s


def acceleration_ratio(log, a_max: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per step: max_i |Δq̇_i|/(a_max,i dt); whether some joint's velocity changes sign with a jump above its
    acceleration limit (the campaign's chattering count); whether some joint jumps above its limit one way and
    straight back the next step (alternation between two active sets)."""
    qdot = np.asarray(log.qdot)
    step = np.diff(qdot, axis=0)
    over = np.abs(step) > a_max * dt * (1.0 + 1e-6)
    sign_change = (over & (qdot[1:] * qdot[:-1] < 0)).any(axis=1)
    alternation = (over[1:] & over[:-1] & (step[1:] * step[:-1] < 0)).any(axis=1)
    return (np.abs(step) / (a_max * dt)).max(axis=1), sign_change, alternation


@pytest.mark.parametrize("runs_fixture", ["lwr_runs", "plate_runs"])
def test_hqp_commands_stay_within_the_acceleration_limit_and_nothing_chatters(runs_fixture: str, request) -> None:
    """hqp: every step within a_max, so no joint velocity changes sign with a jump above it, and none jumps back
    and forth. (The closed forms AP and PWDLS have no acceleration limit: they jump at the 30 Hz frames of the
    tracked human, up to 19 × a_max for AP; the README lists their peaks.)"""
    scenario, runs = request.getfixturevalue(runs_fixture)
    a_max = load_robot(scenario.robot).a_max
    ratio, sign_change, alternation = acceleration_ratio(runs["hqp"], a_max, scenario.dt)
    assert ratio.max() <= 1.0 + 1e-6
    assert not sign_change.any() and not alternation.any()


@pytest.mark.parametrize("method", ["pwdls", "hqp"])
def test_plate_stays_level_and_held_while_the_arms_avoid(plate_runs, method: str) -> None:
    scenario, runs = plate_runs
    log = runs[method]
    assert log.info["plate_tilt_deg"].max() <= PLATE_TILT_DEG
    assert log.info["relative_position_error"].max() <= RELATIVE_POSITION
    assert log.info["relative_rotation_error_deg"].max() <= RELATIVE_ROTATION_DEG
    assert log.min_distance.min() > scenario.d_s
    assert log.min_distance.min() < scenario.d_m, "the human comes inside d_m: the avoidance acts"
    assert log.tracking_error.max() > 0.01, "the plate gives way (it is the lowest task)"
    assert log.reached_goal, "and comes back when the human leaves"
    left = [k for k, n in enumerate(log.joint_names) if n.startswith("left")]
    right = [k for k, n in enumerate(log.joint_names) if n.startswith("right")]
    assert np.abs(log.qdot[:, left]).max() > 0.2 and np.abs(log.qdot[:, right]).max() > 0.02, \
        "the arm the human approaches avoids, the other one follows to keep the plate"


def test_plate_figures(plate_runs, tmp_path: Path) -> None:
    scenario, runs = plate_runs
    written = scenario.extra_figures(runs, tmp_path)
    assert [p.name for p in written] == ["dual-lwr-plate_pwdls_fig16.png", "dual-lwr-plate_hqp_fig16.png"]
    assert all(p.stat().st_size > 10_000 for p in written)


@pytest.mark.parametrize("name", ["lwr-human", "dual-lwr-plate"])
def test_scenarios_run_through_the_cli(name: str, capsys) -> None:
    assert main(["compare", name, "--json", "--duration", "0.5"]) == 0
    result = json.loads(capsys.readouterr().out)
    scenario = get_scenario(name)
    assert result["scenario"] == name
    assert set(result["methods"]) == set(scenario.methods)
    assert result["params"]["d_s"] == scenario.d_s
    for row in result["methods"].values():
        assert row["min_distance"] > scenario.d_i, "the human is still far away at 0.5 s"
        assert row["max_tracking_error"] < 1e-6
