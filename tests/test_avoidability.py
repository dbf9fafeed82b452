"""The campaign's judgments of a breach: could a motion within the limits have avoided it?

``search_avoiding_motion`` must only call a breach avoidable with a witness: the motion it returns is checked
here independently, knot by knot against the velocity, acceleration and position limits and on a 1 ms grid
against the referee's (coal's) distances; and where one pair alone shows that no motion can avoid the breach
(the point cannot retreat as fast as the obstacle approaches), it must find none.
"""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq
from taskqp.campaign.avoidability import avoidable_from_rest, pass_time, search_avoiding_motion
from taskqp.campaign.referee import Referee

D_S = 0.05  # m


def _moving_sphere(start: np.ndarray, velocity: np.ndarray) -> tuple[tq.Sphere, object]:
    sphere = tq.Sphere(0.05, start, name="ball")

    def place(t: float) -> None:
        sphere.position = start + velocity * t

    return sphere, place


def test_pass_time_is_the_closest_approach_of_the_obstacle_path() -> None:
    """An obstacle at c moving at v is closest to p at t + (p − c)·v/|v|²; one moving away, or static, at t."""
    p, v = np.array([1.0, 2.0, 0.0]), np.array([0.5, 0.0, 0.0])
    assert pass_time(1.0, p, np.array([0.0, 0.0, 0.0]), v) == pytest.approx(3.0)
    assert pass_time(1.0, p, np.array([2.0, 0.0, 0.0]), v) == 1.0
    assert pass_time(1.0, p, np.zeros(3), np.zeros(3)) == 1.0


def test_a_motion_found_past_a_slow_sphere_keeps_every_limit_and_d_s_on_the_referee() -> None:
    """A sphere at 0.4 m/s runs through lwr's tool at rest. The search finds a motion that lets it pass, and that
    motion, replayed independently, starts at rest, keeps |q̇| ≤ v_max, |Δq̇| ≤ a_max τ and the position limits at
    every knot, and keeps every pair at least d_s away on a 1 ms grid by the referee's coal distances."""
    robot = tq.load_robot("lwr")
    q0 = robot.q_home.copy()
    state = tq.State(robot, q0)
    tool = state.frame_position(robot.end_effectors[0])
    start, velocity = tool + np.array([0.45, 0.0, 0.0]), np.array([-0.4, 0.0, 0.0])
    sphere, place = _moving_sphere(start, velocity)
    state = tq.State(robot, q0, tq.Scene([sphere]))
    horizon = pass_time(0.0, tool, start, velocity) + 0.2
    referee = Referee(robot, [sphere], near=0.2)

    def lowest_at_rest() -> float:
        lowest = np.inf
        for t in np.arange(0.0, horizon, 0.01):
            place(t)
            lowest = min(lowest, referee.judge(q0).min_distance)
        return lowest

    assert lowest_at_rest() < 0.0  # standing still, the sphere runs into the arm

    search = search_avoiding_motion(state, place, q0, horizon, robot.v_max, robot.a_max, D_S)
    assert search.found is True and search.margin >= 0.0
    times, Q = search.times, search.configurations
    tau = times[1] - times[0]
    U = np.diff(Q, axis=0) / tau
    assert times[-1] == pytest.approx(horizon) and np.array_equal(Q[0], q0)
    assert np.all(np.abs(U) <= robot.v_max + 1e-9)
    assert np.all(np.abs(np.diff(np.vstack([np.zeros(robot.nv), U]), axis=0)) <= robot.a_max * tau + 1e-9)
    assert np.all(np.abs(Q - 0.5 * (robot.q_min + robot.q_max)) <= 0.5 * (robot.q_max - robot.q_min) + 1e-9)
    lowest = np.inf
    for t in np.arange(0.0, horizon, 0.001):
        place(t)
        k = min(int(t / tau), len(U) - 1)
        lowest = min(lowest, referee.judge(Q[k] + (t - times[k]) * U[k]).min_distance)
    assert lowest >= D_S - 1e-3  # the search verifies on a 2 ms grid; between its points the sphere moves 0.8 mm


def test_no_motion_is_found_where_the_point_cannot_retreat_as_fast_as_the_obstacle_approaches() -> None:
    """A sphere at 3 m/s aimed at lwr's elbow from 0.12 m: the elbow's fastest retreat along the normal,
    Σ|nᵀJ_c| v_max,c, is below 3 m/s, so no motion can keep d_s (``avoidable_from_rest`` is False for that pair
    alone), and the search, which looks at every pair, finds none either."""
    robot = tq.load_robot("lwr")
    q0 = robot.q_home.copy()
    state = tq.State(robot, q0)
    elbow = state.frame_position("lwr_link_4")
    direction = np.array([-1.0, 0.0, 0.0])
    start = elbow - direction * (0.065 + 0.05 + 0.12)
    sphere, place = _moving_sphere(start, 3.0 * direction)
    state = tq.State(robot, q0, tq.Scene([sphere]))
    cs = state.critical_set(1.0)
    k = int(np.argmin(cs.distance))
    rate = cs.jacobian_1d[k]
    approach = float(cs.normal[k] @ (3.0 * direction))
    assert float(np.abs(rate) @ robot.v_max) < approach
    assert avoidable_from_rest(rate, approach, robot.v_max, robot.a_max, float(cs.distance[k]), D_S)[
        "avoidable_from_rest"] is False
    horizon = pass_time(0.0, elbow, start, 3.0 * direction) + 0.2
    search = search_avoiding_motion(state, place, q0, horizon, robot.v_max, robot.a_max, D_S)
    assert search.found is False and search.margin < 0.0


def test_a_campaign_row_carries_the_witness_of_its_avoidable_first_breach() -> None:
    """Episode 8105 of seed 2026 (lwr, wqp, 6 obstacles): the controller breaches d_s on a point that could
    have avoided it from rest, and the campaign's search finds a motion within the limits that keeps every
    movable pair beyond d_s until that obstacle has passed (1.7 cm to spare when recorded); the report's goal
    line counts the episode."""
    from taskqp.campaign.config import CampaignConfig
    from taskqp.campaign.episode import run_episode
    from taskqp.campaign.report import avoided_by_a_motion, goals

    row, _ = run_episode(CampaignConfig(), 2026, 8105)
    first = row["first_breach"]
    assert (row["robot"], row["method"]) == ("lwr", "wqp")
    assert first["avoidable_from_rest"] is True
    assert first["t"] < first["search_horizon"] <= row["duration"]
    assert first["avoiding_motion"] is True and first["avoiding_margin"] >= 0.0
    assert avoided_by_a_motion(row)
    line = next(g for g in goals([row]) if "a motion within the limits avoids" in g["goal"])
    assert (line["count"], line["met"]) == (1, False)


def test_a_breach_judged_unavoidable_at_its_configuration_can_still_have_a_witness() -> None:
    """Episode 23 of the README's single-obstacle table (seed 16, 0.5–1.0 m/s, lead time 0.5 s, reaction time
    0.1 s): ``wqp`` breaches d_s on lwr_link_3 by the shoulder, where the point's fastest retreat at that
    configuration is slower than the point cloud approaches, so the per-pair test calls it unavoidable from rest.
    Yet a motion from the episode's start that keeps every movable pair beyond d_s exists (6.7 cm to spare when
    recorded): the campaign searches every movable first breach, and the goal line counts this one."""
    from taskqp.campaign.config import CampaignConfig
    from taskqp.campaign.episode import run_episode
    from taskqp.campaign.report import avoided_by_a_motion, first_breach_kind, goals

    config = CampaignConfig(robots=("lwr",), methods=("hqp", "wqp"), speed=(0.5, 1.0), static_fraction=0.0,
                            dt=(0.001, 0.005), duration=(1.0, 1.5), obstacles=(1, 1), lead_time=0.5,
                            reaction_time=0.1)
    row, _ = run_episode(config, 16, 23)
    first = row["first_breach"]
    assert (row["method"], first["link"]) == ("wqp", "lwr_link_3")
    assert first_breach_kind(row) == "slower" and first["avoidable_from_rest"] is False
    assert first["avoiding_motion"] is True and first["avoiding_margin"] >= 0.0
    line = next(g for g in goals([row]) if "a motion within the limits avoids" in g["goal"])
    assert avoided_by_a_motion(row) and (line["count"], line["met"]) == (1, False)
