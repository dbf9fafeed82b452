"""CollisionConstraint(lookahead=...): damper rows at the moving obstacles' predicted positions.

A look-ahead row of horizon τ is the velocity damper of the scene with every moving obstacle moved τ along its
velocity and held still there, with the gain (d_i − d_s)/τ: n_τᵀJ_o q̇ ≥ (d_s − d_τ)/τ. Checked against a State
built on that moved scene, against finite differences of the predicted distance, and in closed loop on a
campaign episode whose breach a motion from the start avoids.
"""

from __future__ import annotations

import numpy as np
import pytest

import taskqp as tq
from taskqp.constraints.base import StepContext

D_S, D_I = 0.05, 0.4


def _scene(robot: tq.Robot, q: np.ndarray) -> tuple[list[tq.Obstacle], np.ndarray]:
    """A sphere and a box moving toward the elbow, and a static sphere near it; the elbow position (m)."""
    elbow = tq.State(robot, q).frame_position("lwr_link_4")
    velocity = np.array([-0.6, 0.2, 0.0])
    ball = tq.Sphere(0.05, elbow + np.array([0.35, -0.1, 0.05]), velocity=velocity, name="ball")
    c, s = np.cos(0.4), np.sin(0.4)
    crate = tq.Box([0.1, 0.2, 0.1], elbow + np.array([-0.3, 0.2, 0.3]), velocity=-velocity, name="crate",
                   rotation=np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    still = tq.Sphere(0.04, elbow + np.array([0.0, 0.25, -0.05]), name="still")
    return [ball, crate, still], elbow


def _moved(obstacles: list[tq.Obstacle], tau: float) -> list[tq.Obstacle]:
    """Copies of the moving obstacles ``tau`` s ahead on their paths, held still there."""
    moved = []
    for o in obstacles:
        if not np.any(o.velocity):
            continue
        if isinstance(o, tq.Sphere):
            moved.append(tq.Sphere(o.radius, o.position + tau * o.velocity, name=o.name))
        else:
            moved.append(tq.Box(o.size, o.position + tau * o.velocity, name=o.name, rotation=o.rotation))
    return moved


@pytest.mark.parametrize("tau", [0.1, 0.2, 0.35])
def test_a_lookahead_row_is_the_damper_of_the_scene_moved_ahead(tau: float) -> None:
    """Per horizon τ, the active look-ahead rows equal the dampers of a State whose moving obstacles stand τ
    ahead, with gain ξ_τ = (d_i − d_s)/τ (the velocity term vanishes: the motion is in the position), for the
    pairs whose obstacle is still approaching its point there (n_τᵀv > 0); the static obstacle gets none; every
    horizon has one row per robot–obstacle pair."""
    robot = tq.load_robot("lwr")
    q = robot.q_home.copy()
    obstacles, _ = _scene(robot, q)
    state = tq.State(robot, q, tq.Scene(obstacles))
    constraint = tq.CollisionConstraint(d_s=D_S, d_i=D_I, lookahead=(tau,))
    rows = constraint.rows(state, StepContext(0.002))
    present = tq.CollisionConstraint(d_s=D_S, d_i=D_I).rows(state, StepContext(0.002))
    pairs = len(robot.links) * len(obstacles)
    assert rows.G.shape == (present.G.shape[0] + pairs, robot.nv)
    ahead = {name: (g, low) for name, g, low in zip(rows.names[present.G.shape[0]:], rows.G[present.G.shape[0]:],
                                                     rows.lower[present.G.shape[0]:], strict=True)
             if np.isfinite(low)}
    assert ahead, "the moving obstacles come within d_i on their paths"
    assert not any("still" in name for name in ahead)

    reference = tq.State(robot, q, tq.Scene(_moved(obstacles, tau)))
    G, lower, _, names = tq.CollisionConstraint(d_s=D_S, d_i=D_I, xi=(D_I - D_S) / tau).damper(reference)
    velocity = {o.name: o.velocity for o in obstacles}
    approaching = {f"collision:{p.link}-{p.obstacle}": float(p.normal @ velocity[p.obstacle]) > 0.0
                   for p in reference.critical_points(D_I)}
    expected = {f"{name}@{tau:g}s": (g, low) for name, g, low in zip(names, G, lower, strict=False)
                if np.isfinite(low) and approaching[name]}
    assert set(ahead) == set(expected)
    for name, (g, low) in ahead.items():
        np.testing.assert_allclose(g, expected[name][0], atol=1e-12)
        assert low == pytest.approx(expected[name][1], abs=1e-12)


def test_no_lookahead_row_for_an_obstacle_that_would_have_passed_through_the_link() -> None:
    """A sphere 0.3 m in front of the elbow coming straight at it at 1 m/s: at τ = 0.1 s it still approaches (a
    row pushing the elbow away from it); at τ = 0.6 s the prediction has it 0.3 m past the elbow, where the normal
    would point back at the sphere as it comes: that horizon gives the elbow no row."""
    robot = tq.load_robot("lwr")
    q = robot.q_home.copy()
    elbow = tq.State(robot, q).frame_position("lwr_link_4")
    direction = np.array([-1.0, 0.0, 0.0])
    ball = tq.Sphere(0.05, elbow - 0.3 * direction, velocity=direction, name="ball")
    state = tq.State(robot, q, tq.Scene([ball]))
    rows = tq.CollisionConstraint(d_s=D_S, d_i=D_I, lookahead=(0.1, 0.6)).rows(state, StepContext(0.002))
    active = [name for name, low in zip(rows.names, rows.lower, strict=True) if np.isfinite(low)]
    assert "collision:lwr_link_4-ball@0.1s" in active
    assert "collision:lwr_link_4-ball@0.6s" not in active


def test_a_lookahead_row_is_the_first_order_change_of_the_predicted_distance() -> None:
    """n_τᵀJ_o of a look-ahead row is the derivative of the predicted distance d(q + ε u, p + τ v) in ε (central
    differences, ε = 1e-6 rad), and its bound is (d_s − d_τ)/τ with d_τ that distance at ε = 0."""
    robot = tq.load_robot("lwr")
    q = robot.q_home.copy()
    obstacles, _ = _scene(robot, q)
    tau = 0.3
    state = tq.State(robot, q, tq.Scene(obstacles))
    rows = tq.CollisionConstraint(d_s=D_S, d_i=D_I, lookahead=(tau,)).rows(state, StepContext(0.002))
    moved = tq.State(robot, q, tq.Scene(_moved(obstacles, tau)))
    u = np.random.default_rng(3).normal(size=robot.nv)
    eps = 1e-6

    def distances(configuration: np.ndarray) -> dict[str, float]:
        moved.update(configuration)
        return {f"collision:{p.link}-{p.obstacle}@{tau:g}s": p.distance for p in moved.critical_points(D_I + 0.05)}

    at, plus, minus = distances(q), distances(q + eps * u), distances(q - eps * u)
    checked = 0
    for name, g, low in zip(rows.names, rows.G, rows.lower, strict=True):
        if "@" not in name or not np.isfinite(low):
            continue
        assert (plus[name] - minus[name]) / (2 * eps) == pytest.approx(float(g @ u), abs=1e-6)
        assert low == pytest.approx((D_S - at[name]) / tau, abs=1e-12)
        checked += 1
    assert checked >= 3


def test_lookahead_moves_the_arm_before_the_present_damper_sees_the_obstacle() -> None:
    """A sphere 0.9 m from the elbow (beyond d_i: no present row) coming at 1.2 m/s: with lookahead=(0.5,)
    the ``wqp`` step already opens the pair's predicted distance at the rate its row asks; without, q̇ = 0."""
    robot = tq.load_robot("lwr")
    q = robot.q_home.copy()
    elbow = tq.State(robot, q).frame_position("lwr_link_4")
    direction = np.array([-1.0, 0.0, 0.0])
    ball = tq.Sphere(0.05, elbow - 0.9 * direction, velocity=1.2 * direction, name="ball")
    state = tq.State(robot, q, tq.Scene([ball]))
    assert state.min_distance()[0] > D_I
    hold = tq.PostureTask(q, gain=1.0)
    plain = tq.solve(state, [hold], method="wqp", constraints=[tq.CollisionConstraint(d_s=D_S, d_i=D_I)], dt=0.002)
    assert np.abs(plain.qdot).max() < 1e-9
    ahead = tq.CollisionConstraint(d_s=D_S, d_i=D_I, lookahead=(0.5,))
    solution = tq.solve(state, [hold], method="wqp", constraints=[ahead], dt=0.002)
    rows = ahead.rows(state, StepContext(0.002))
    active = np.isfinite(rows.lower)
    assert active.any() and np.abs(solution.qdot).max() > 0.05
    assert np.all(rows.G[active] @ solution.qdot >= rows.lower[active] - 1e-6)


def test_lookahead_removes_a_breach_that_a_motion_from_the_start_avoids() -> None:
    """Episode 81 of the README's single-obstacle table (seed 16, 0.5–1.0 m/s, ``hqp``): without look-ahead the
    arm breaches d_s on lwr_link_3 by the shoulder, a breach the campaign's witness search proves avoidable; with
    ``lookahead=(0.1, 0.25, 0.5)`` the same episode keeps d_s throughout."""
    from taskqp.campaign.config import CampaignConfig
    from taskqp.campaign.episode import run_episode
    from taskqp.campaign.report import first_breach_kind

    config = CampaignConfig(robots=("lwr",), methods=("hqp", "wqp"), speed=(0.5, 1.0), static_fraction=0.0,
                            dt=(0.001, 0.005), duration=(1.0, 1.5), obstacles=(1, 1))
    row, _ = run_episode(config, 16, 81)
    assert row["method"] == "hqp" and first_breach_kind(row) == "slower"
    assert row["first_breach"]["avoiding_motion"] is True
    ahead, _ = run_episode(CampaignConfig(**{**config.__dict__, "lookahead": (0.1, 0.25, 0.5)}), 16, 81)
    assert ahead["steps_below_ds"] == 0 and ahead["min_distance"] > D_S
    assert ahead["accel_steps"] == 0 and ahead["steps_below_ds_ok"] == 0


@pytest.mark.parametrize("bad", [(0.0,), (-0.1,), (float("nan"),), (6.0,), ("soon",), object()])
def test_lookahead_horizons_are_checked(bad: object) -> None:
    with pytest.raises(tq.InvalidInputError, match="lookahead"):
        tq.CollisionConstraint(lookahead=bad)  # type: ignore[arg-type]


def test_lookahead_accepts_one_number_and_sorts_the_horizons() -> None:
    assert tq.CollisionConstraint(lookahead=0.2).lookahead == (0.2,)
    assert tq.CollisionConstraint(lookahead=[0.5, 0.1, 0.5]).lookahead == (0.1, 0.5)
