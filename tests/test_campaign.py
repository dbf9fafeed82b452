"""taskqp campaign: a 100-episode campaign on 2 Dask workers and its figures, the referee against closed-form
distances, the same numbers on 1 and 2 workers, replay, bad input, an unreachable scheduler, Ctrl-C and resume.

The 100-episode campaign runs once per test session (a file lock shares it between the xdist workers) with
short episodes (0.05–0.1 s of simulated time) so that it takes well under a minute on two busy cores.
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import taskqp as tq
from taskqp.campaign.config import CampaignConfig
from taskqp.campaign.draw import episode_rng
from taskqp.campaign.episode import TIMING_KEYS
from taskqp.campaign.referee import Referee
from taskqp.campaign.report import REFEREE_TOLERANCE, format_report, summarize
from taskqp.campaign.runner import CampaignDependencyError, _distributed, read_results, run_campaign
from taskqp.cli import main

SHORT = ["--duration", "0.05", "0.1", "--seed", "7"]
SHORT_CONFIG = CampaignConfig(duration=(0.05, 0.1))


@pytest.fixture(scope="session")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``taskqp campaign --episodes 100 --workers 2 --json`` (run once per session) and its results file."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # one folder per session
    out, results = root / "campaign_100.json", root / "campaign_100.jsonl"
    with open(root / "campaign_100.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not out.exists():
            proc = subprocess.run([sys.executable, "-m", "taskqp.cli", "campaign", "--episodes", "100", "--workers",
                                   "2", "--json", "--results", str(results), *SHORT], capture_output=True, text=True,
                                  timeout=600)
            assert proc.returncode == 0, proc.stderr[-3000:]
            out.write_text(proc.stdout)
    return {"output": json.loads(out.read_text()), "results": results}


def test_campaign_runs_100_episodes_without_exception_nan_or_referee_disagreement(campaign: dict) -> None:
    rows = campaign["output"]["episodes"]
    assert sorted(r["index"] for r in rows) == list(range(100))
    assert len(read_results(campaign["results"])) == 100  # one line per episode, as written
    assert {r["method"] for r in rows} == {"hqp", "wqp", "ex", "ap", "primary", "smooth"}
    assert {r["robot"] for r in rows} == {"planar5", "lwr", "dual_lwr"}
    assert [r["index"] for r in rows if r["exception"]] == []
    assert [r["index"] for r in rows if r["nonfinite_steps"]] == []
    # the library's pair distances equal coal's on primitive shapes, and every pair is reported
    assert max(r["referee_diff_primitive"] for r in rows) <= REFEREE_TOLERANCE
    assert max(r["referee_diff_box"] for r in rows) <= REFEREE_TOLERANCE  # box pairs while apart
    assert sum(r["referee_missing"] for r in rows) == 0
    assert sum(r["referee_below_bound"] for r in rows) == 0
    assert all(r["steps"] == r["steps_planned"] for r in rows)
    summary = campaign["output"]["summary"]
    assert summary["overall"]["episodes"] == 100
    assert sum(g["episodes"] for g in summary["speed_bands"].values()) == 100


def test_campaign_has_no_silent_breach_and_no_limit_excess(campaign: dict) -> None:
    """No step below d_s with status "ok", no QP step beyond a joint-position or velocity limit, no closed-form
    |q̇|∞ above 10 × v_max with status "ok", never still while below d_s; the QPs (with AccelerationLimits) never
    exceed the acceleration limit; wqp/hqp never still while below d_s, the closed forms never with status "ok"."""
    overall = campaign["output"]["summary"]["overall"]
    rows = campaign["output"]["episodes"]
    assert [r["index"] for r in rows if r["steps_below_ds_ok"]] == []
    assert overall["silent_breach"] == 0
    assert overall["limit_excess"] == 0
    assert [r["index"] for r in rows if r["method"] in ("wqp", "hqp") and r["frozen_steps_below_ds"]] == []
    assert [r["index"] for r in rows if r["frozen_steps_below_ds_ok"]] == []
    assert [r["index"] for r in rows if r["method"] in ("hqp", "wqp") and r["accel_steps"]] == []


def test_same_numbers_on_one_and_two_workers(campaign: dict, tmp_path: Path) -> None:
    """Episodes 0-5 rerun on a single worker give the rows of the 2-worker campaign (timings aside)."""
    config = CampaignConfig(duration=(0.05, 0.1))
    single = run_campaign(config, 7, 6, workers=1, results=tmp_path / "one.jsonl", progress=False)
    two = {r["index"]: r for r in campaign["output"]["episodes"]}
    for row in single:
        expected = {k: v for k, v in two[row["index"]].items() if k not in TIMING_KEYS}
        assert {k: v for k, v in row.items() if k not in TIMING_KEYS} == expected


def test_episode_generator_depends_on_seed_and_index_only() -> None:
    a = episode_rng(7, 3).uniform(size=4)
    assert np.array_equal(a, np.random.default_rng(np.random.SeedSequence(7).spawn(4)[3]).uniform(size=4))
    assert not np.array_equal(a, episode_rng(7, 4).uniform(size=4))
    assert not np.array_equal(a, episode_rng(8, 3).uniform(size=4))


def test_referee_matches_the_closed_form_sphere_capsule_distance() -> None:
    """coal through the referee: distance of a sphere to each lwr capsule = |c − closest axis point| − r − R."""
    robot = tq.load_robot("lwr")
    sphere = tq.Sphere(0.07, [0.35, -0.2, 0.55], name="ball")
    verdict = Referee(robot, [sphere], near=np.inf).judge(robot.q_home)
    state = tq.State(robot, robot.q_home)
    for k, (link, _) in enumerate(Referee(robot, [sphere]).keys):
        shape = next(s for s in robot.links if s.name == link)
        placement = state.data.oMi[shape.joint]
        a, b = placement.act(shape.a_local), placement.act(shape.b_local)
        axis = b - a
        s = 0.0 if axis @ axis == 0 else np.clip((sphere.position - a) @ axis / (axis @ axis), 0.0, 1.0)
        expected = np.linalg.norm(sphere.position - (a + s * axis)) - shape.radius - sphere.radius
        assert abs(verdict.distance[k] - expected) < 1e-12


def test_referee_culling_keeps_the_minimum_and_every_near_figure_exact() -> None:
    """Bounding-sphere culling: with ``near`` = 0.15 m the referee's minimum, closest pair, point and normal equal
    those of computing every pair, and so does every (link, obstacle) figure at or below 0.15 m, on random
    states of dual_lwr among spheres, capsules, boxes and a point cloud (far ones included)."""
    robot = tq.load_robot("dual_lwr")
    rng = np.random.default_rng(3)
    for trial in range(6):
        obstacles = [tq.Sphere(0.05, rng.uniform(-1.0, 1.0, 3) + [0, 0, 0.6]),
                     tq.Capsule(0.04, 0.3, rng.uniform(-1.0, 1.0, 3) + [0, 0, 0.6]),
                     tq.Box([0.1, 0.2, 0.15], rng.uniform(-1.0, 1.0, 3) + [0, 0, 0.6]),
                     tq.PointCloud(rng.uniform(-0.1, 0.1, (5, 3)) + rng.uniform(-1.0, 1.0, 3) + [0, 0, 0.6],
                                   radius=0.02)]
        q = rng.uniform(robot.q_min, robot.q_max)
        full = Referee(robot, obstacles, near=np.inf).judge(q)
        culled_referee = Referee(robot, obstacles, near=0.15)
        culled = culled_referee.judge(q)
        assert culled.min_distance == full.min_distance and culled.min_key == full.min_key
        assert np.array_equal(culled.min_point, full.min_point) and np.array_equal(culled.min_normal, full.min_normal)
        near = full.distance <= 0.15
        assert np.array_equal(culled.distance[near], full.distance[near])
        judged = ~np.isnan(culled.distance)
        assert np.array_equal(culled.distance[judged], full.distance[judged])
        assert culled_referee.pairs_computed < len(culled_referee._pair_key), trial


def test_replay_reproduces_the_row_and_writes_animation_and_figure(campaign: dict, tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture) -> None:
    index = next(r["index"] for r in campaign["output"]["episodes"] if r["method"] == "hqp")
    assert main(["campaign", *SHORT, "--replay", str(index), "--json", "--out", str(tmp_path)]) == 0
    row = json.loads(capsys.readouterr().out)
    expected = next(r for r in campaign["output"]["episodes"] if r["index"] == index)
    assert {k: v for k, v in row.items() if k not in TIMING_KEYS} == \
        {k: v for k, v in expected.items() if k not in TIMING_KEYS}
    html = tmp_path / f"campaign_7_{index}.html"
    png = tmp_path / f"campaign_7_{index}_three_panel.png"
    assert "meshcat" in html.read_text().lower()
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_names_the_goals_and_the_failing_episodes(campaign: dict) -> None:
    rows = campaign["output"]["episodes"]
    text = format_report(summarize(rows), replay="taskqp campaign --replay")
    for title in ("| method |", "| fastest obstacle |", "| goal (issue 16) |", "Referee (coal)"):
        assert title in text
    failing = summarize(rows)["failing"]
    assert all(f"- {f['index']}: " in text for f in failing[:20])


def test_standing_still_below_ds_fails_a_qp_always_and_a_closed_form_only_with_status_ok() -> None:
    """Issue 16 item 4 (wqp/hqp must move away) against the standards' rule for every method (never still and
    "ok"); rows written before the ok-count existed are judged by its upper bound."""
    still = {"steps": 10, "steps_below_ds": 4, "frozen_steps_below_ds": 3}
    rows = [dict(still, index=0, method="hqp", frozen_steps_below_ds_ok=0, steps_below_ds_ok=0),
            dict(still, index=1, method="ex", frozen_steps_below_ds_ok=0, steps_below_ds_ok=0),
            dict(still, index=2, method="ap", frozen_steps_below_ds_ok=2, steps_below_ds_ok=2),
            dict(still, index=3, method="smooth", steps_below_ds_ok=0),  # an older row, no ok-count
            dict(still, index=4, method="primary", steps_below_ds_ok=1)]
    summary = summarize(rows)
    assert [(f["index"], "frozen" in f["reasons"]) for f in summary["failing"]] == [(0, True), (2, True),
                                                                                    (4, True)]
    goals = {g["goal"].split(" (")[0]: g for g in summary["goals"]}
    assert goals["wqp/hqp: never standing still while a pair is below d_s"]["count"] == 3
    assert goals["closed forms: never standing still below d_s with status ok"]["count"] == 2 + 1
    assert goals["lwr, wqp/hqp, obstacles up to 1 m/s: no episode below d_s"]["met"] is None  # no lwr episode
    assert "n/a (no such episode)" in format_report(summary, replay="taskqp campaign --replay")


@pytest.mark.parametrize(("args", "message"), [
    (["--robots", "planar5,nosuchbot"], "valid robots: dual_lwr, lwr, panda, planar3, planar4, planar5, ur5, xarm7"),
    (["--methods", "hqp,dls"], "valid methods: hqp, wqp, ex, ap, primary, smooth"),
    (["--episodes", "-5"], "--episodes"),
    (["--episodes", "0"], "--episodes"),
    (["--workers", "0"], "--workers"),
    (["--speed", "-1", "1"], "--speed"),
    (["--speed", "1", "500"], "--speed"),
    (["--speed", "1.5", "0.5"], "speed range"),
    (["--dt", "0", "0.002"], "--dt"),
    (["--dt", "-0.001", "0.002"], "--dt"),
    (["--dt", "0.001", "5"], "--dt"),
    (["--obstacles", "3", "999"], "--obstacles"),
    (["--reaction-time", "-0.1"], "--reaction-time"),
    (["--reaction-time", "5"], "--reaction-time"),
    (["--lead-time", "-1"], "--lead-time"),
])
def test_bad_input_exits_2_with_usage(args: list[str], message: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["campaign", *args])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "usage: taskqp campaign" in err
    assert message in err


def test_unreachable_scheduler_fails_within_10_s_with_a_clear_message(capsys: pytest.CaptureFixture) -> None:
    _distributed()  # the import of Dask (seconds on a loaded machine) is not part of the connection attempt
    started = time.monotonic()
    code = main(["campaign", "--episodes", "2", "--scheduler", "tcp://127.0.0.1:9", "--results", "/dev/null"])
    assert code == 1
    assert time.monotonic() - started < 10.0
    assert "cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'" in capsys.readouterr().err


def test_missing_dask_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(CampaignDependencyError, match=r"taskqp\[campaign\]"):
        _distributed()


def test_ctrl_c_keeps_written_episodes_and_resume_completes(tmp_path: Path) -> None:
    results = tmp_path / "run.jsonl"
    options = ["campaign", "--episodes", "8", "--workers", "2", "--duration", "0.3", "0.4", "--seed", "3"]
    # SIGINT restored to its default in the child: a shell's background job would otherwise ignore it
    proc = subprocess.Popen([sys.executable, "-m", "taskqp.cli", *options, "--results", str(results)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if results.exists() and len(results.read_text().splitlines()) >= 1:
            break
        time.sleep(0.2)
    assert proc.poll() is None, "the campaign ended before it could be interrupted"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    kept = read_results(results)
    assert 1 <= len(kept) < 8
    assert main([*options, "--resume", str(results), "--json"]) == 0
    rows = read_results(results)
    assert sorted(r["index"] for r in rows) == list(range(8))  # nothing lost, nothing run twice
    assert [r for r in rows[:len(kept)]] == kept


def test_help_documents_every_option(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["campaign", "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    for option in ("--episodes", "--seed", "--workers", "--scheduler", "--json", "--robots", "--methods", "--speed",
                   "--static-fraction", "--dt", "--duration", "--obstacles", "--accel-limit", "--reaction-time",
                   "--lead-time", "--results", "--resume", "--markdown", "--replay", "--out"):
        assert option in text
    assert "m/s" in text and "rad/s²" in text


def test_reaction_time_reaches_the_qp_collision_constraint(capsys: pytest.CaptureFixture) -> None:
    """--reaction-time sets CollisionConstraint(reaction_time=...) of the QP episodes (with the robot's a_max) and
    changes the fingerprint; the closed forms take no collision constraint."""
    from taskqp.campaign.command import _config
    from taskqp.campaign.draw import draw_episode
    from taskqp.campaign.episode import _Episode, robot_for
    from taskqp.cli import _parser

    args = _parser().parse_args(["campaign", "--reaction-time", "0.1", "--robots", "lwr", "--methods", "hqp"])
    config = _config(args)
    assert config.reaction_time == 0.1 and config.fingerprint(0) != CampaignConfig().fingerprint(0)
    robot = robot_for("lwr")
    episode = _Episode(draw_episode(config, 0, 0, robot), config, robot)
    collision = [c for c in episode.constraints if isinstance(c, tq.CollisionConstraint)]
    assert len(collision) == 1 and collision[0].reaction_time == 0.1
    assert np.array_equal(collision[0].a_max, robot.a_max)
    assert any(isinstance(c, tq.AccelerationLimits) for c in episode.constraints)
    with pytest.raises(tq.InvalidInputError, match="reaction_time"):
        CampaignConfig(reaction_time=-1.0)


def test_lead_time_starts_moving_obstacles_upstream_and_changes_nothing_else() -> None:
    """--lead-time T: a moving obstacle starts T s back on its path (reaching its drawn place at t = T, the
    episode otherwise the same draw); static obstacles stay; without it the fingerprint is the old one."""
    from taskqp.campaign.draw import draw_episode
    from taskqp.campaign.episode import robot_for

    robot = robot_for("lwr")
    base = CampaignConfig(robots=("lwr",), methods=("hqp",), static_fraction=0.0, obstacles=(1, 1))
    led = CampaignConfig(robots=("lwr",), methods=("hqp",), static_fraction=0.0, obstacles=(1, 1), lead_time=0.5)
    assert "lead_time" not in base.to_dict() and CampaignConfig.from_dict(led.to_dict()) == led
    moved = 0
    for index in range(4):
        a, b = draw_episode(base, 3, index, robot), draw_episode(led, 3, index, robot)
        assert np.array_equal(a.q0, b.q0) and a.dt == b.dt
        for oa, ob in zip(a.obstacles, b.obstacles, strict=True):
            assert np.array_equal(oa["velocity"], ob["velocity"])
            upstream = oa["position"] - 0.5 * oa["velocity"]
            assert np.allclose(ob["position"], upstream) or np.array_equal(ob["position"], oa["position"])
            moved += bool(np.allclose(ob["position"], upstream))
    assert moved >= 2


def test_a_real_arm_runs_a_campaign_episode() -> None:
    """A real arm of example-robot-data (the Panda, meshes as convex hulls) runs a short QP episode with the coal
    referee on its collision meshes: no exception, no NaN, no limit or acceleration excess, no breach."""
    from taskqp.campaign.episode import run_episode

    config = CampaignConfig(robots=("panda",), methods=("hqp",), obstacles=(1, 2), duration=(0.05, 0.05))
    row, _ = run_episode(config, 3, 0)
    assert row["robot"] == "panda" and row["exception"] is None and row["steps"] == row["steps_planned"]
    assert row["nonfinite_steps"] == row["q_excess_steps"] == row["v_excess_steps"] == row["accel_steps"] == 0
    assert row["steps_below_ds"] == 0 and row["referee_missing"] == 0


def test_closed_form_limits_keep_the_paper_controllers_within_the_acceleration_limits() -> None:
    """--closed-form-limits: the same closed-form episodes (ex, ap, primary, smooth; moving obstacles) with every
    command reached from the previous one within the velocity and acceleration limits: no step above either
    limit, no chattering, no silent breach; without the option the same draws jump above the limit."""
    from taskqp.campaign.episode import run_episode

    common = dict(robots=("planar5", "lwr"), methods=("ex", "ap", "primary", "smooth"), duration=(0.15, 0.15),
                  obstacles=(2, 4), static_fraction=0.0)
    limited, free = CampaignConfig(closed_form_limits=True, **common), CampaignConfig(**common)
    assert "closed_form_limits" not in free.to_dict() and CampaignConfig.from_dict(limited.to_dict()) == limited
    jumps = 0
    for index in range(6):
        row, _ = run_episode(limited, 11, index)
        assert row["exception"] is None and row["nonfinite_steps"] == 0
        assert row["accel_steps"] == row["chatter_steps"] == row["v_excess_steps"] == 0, row["method"]
        assert row["steps_below_ds_ok"] == 0
        jumps += run_episode(free, 11, index)[0]["accel_steps"]
    assert jumps > 0
    with pytest.raises(tq.InvalidInputError, match="closed_form_limits"):
        CampaignConfig(closed_form_limits="yes")  # type: ignore[arg-type]


def test_a_relaxed_hqp_step_stays_within_the_acceleration_limit_despite_the_solver_tolerance() -> None:
    """Episode 6221 of the standing 10,000-episode campaign (seed 2026; dual_lwr, hqp, relaxed on most steps)
    once sent one command 1.03e-5 of the limit above it: the QP solution met its bounds only to the solver's
    primal tolerance. The solution is now clipped into the hard bounds: no step above the acceleration limit."""
    from taskqp.campaign.episode import run_episode

    row, _ = run_episode(CampaignConfig(), 2026, 6221)
    assert (row["robot"], row["method"]) == ("dual_lwr", "hqp") and row["statuses"].get("relaxed", 0) > 400
    assert row["accel_steps"] == 0 and row["peak_accel_ratio"] <= 1.0 + 1e-9


def test_a_level_pinned_below_relaxed_rows_is_solved_after_widening_not_failed() -> None:
    """Episode 4040 of the standing campaign's seed with ``--reaction-time 0.1`` (lwr, hqp, 9 obstacles): at
    step 323 the posture level, below relaxed collision rows and the levels above pinned at their optimum, was
    refused by every installed backend (rounding left z = 0, feasible by construction, just outside the rows).
    The last retry widens its rows and bounds by 1e-7 relative: no step is "failed"."""
    from taskqp.campaign.episode import run_episode

    row, _ = run_episode(CampaignConfig(reaction_time=0.1), 2026, 4040)
    assert (row["robot"], row["method"], row["obstacles"]) == ("lwr", "hqp", 9)
    assert row["statuses"].get("relaxed", 0) > 100 and "failed" not in row["statuses"]


def test_into_bounds_clips_a_tolerance_excess_silently_and_reports_a_larger_one() -> None:
    """``into_bounds``: inside the bounds x is returned as is; 1e-7 rad/s over is clipped without a word; 1e-3
    rad/s over is clipped and reported in info["bound_excess"] (rad/s)."""
    from taskqp.solvers.qp import into_bounds

    lb, ub = np.array([-1.0, -np.inf]), np.array([1.0, 0.5])
    inside, info = np.array([0.3, -7.0]), {}
    assert into_bounds(inside, lb, ub, info) is inside and info == {}
    assert np.array_equal(into_bounds(np.array([1.0 + 1e-7, 0.0]), lb, ub, info), [1.0, 0.0]) and info == {}
    assert np.array_equal(into_bounds(np.array([0.0, 0.501]), lb, ub, info), [0.0, 0.5])
    assert info["bound_excess"] == pytest.approx(1e-3)


def test_rows_count_the_steps_whose_collision_rows_were_relaxed_before_the_first_breach() -> None:
    """``collision_relaxed_before_breach``: the steps before the first breach of d_s on which the QP relaxed
    collision rows (they could not all hold within the velocity and acceleration limits). Seed 77 on lwr up to
    1 m/s: episodes 18 (wqp, 6 moving obstacles) and 20 (wqp, 4) have such steps before they breach first on a
    point that could outrun its obstacle alone. In 18 one velocity within the limits could have opened every
    near pair at once (``first_breach["joint_margin"]`` > 0); in 20 none could, though that pair alone was
    avoidable from rest. Episode 33 (wqp, 1 obstacle) never needs them and never breaches."""
    from taskqp.campaign.episode import run_episode
    from taskqp.campaign.report import avoidable_first_breach, first_breach_kind

    config = CampaignConfig(robots=("lwr",), methods=("hqp", "wqp"), speed=(0.1, 1.0))
    together, _ = run_episode(config, 77, 18)
    assert (together["method"], together["obstacles"]) == ("wqp", 6)
    assert first_breach_kind(together) == "outrunnable" and together["collision_relaxed_before_breach"] > 0
    # one velocity within the limits opened every pair within d_s + 5 cm at once (the LP of joint_retreat_margin):
    # the rows could not all hold because of the acceleration limit, not of the geometry
    assert together["first_breach"]["joint_margin"] > 0
    trapped, _ = run_episode(config, 77, 20)
    assert (trapped["method"], trapped["obstacles"]) == ("wqp", 4)
    assert first_breach_kind(trapped) == "outrunnable" and trapped["collision_relaxed_before_breach"] > 0
    first = trapped["first_breach"]
    assert first["joint_margin"] < 0 and avoidable_first_breach(trapped)
    # that pair alone: the arm starting at rest could have matched the approach within the start gap
    assert first["start_distance"] - 0.05 >= first["catch_up_distance"] > 0 and first["avoidable_from_rest"]
    assert first["catch_up_distance"] == pytest.approx(first["approach_speed"] ** 2 / (2 * first["retreat_accel"]))
    clear, _ = run_episode(config, 77, 33)
    assert first_breach_kind(clear) == "none" and clear["collision_relaxed_before_breach"] == 0


def test_a_breach_is_avoidable_from_rest_when_the_point_matches_the_approach_within_the_start_gap() -> None:
    """``avoidable_from_rest``: a point at rest that accelerates along the normal at a = Σ|nᵀJ_c| a_max,c up to its
    retreat speed closes the gap to an obstacle approaching at v by v²/(2a) before it matches v. Checked against a
    1-D simulation of that race (1 µs steps): the pair stays above d_s exactly when the start gap is at least
    v²/(2a), and never when the retreat speed is below v; an obstacle moving away needs no catching up. A joint
    at the position limit on the side that would open the pair does not count (``free_to_retreat``)."""
    from taskqp.campaign.avoidability import avoidable_from_rest, free_to_retreat

    robot = tq.load_robot("lwr")
    q = 0.5 * (robot.q_min + robot.q_max)
    q[0], q[1] = robot.q_max[0], robot.q_min[1] + 0.5
    state = tq.State(robot, q)
    free = free_to_retreat(state, np.array([1.0, 1.0, 0, 0, 0, 0, 0]))
    assert not free[0] and free[1:].all()  # joint 1 at its upper limit cannot add to a rate that needs it to rise
    assert free_to_retreat(state, -np.ones(7)).all()

    rate, a_max, d_s = np.array([0.2, 0.1, 0.0]), np.array([10.0, 20.0, 30.0]), 0.05  # a = 4 m/s²
    v_max = np.array([2.0, 2.0, 2.0])
    retreat = float(rate @ v_max)                                                      # 0.6 m/s

    def closest(start: float, v: float) -> float:
        d, u, dt = start, 0.0, 1e-6
        lowest = d
        while u < v:                       # the gap shrinks until the point moves as fast as the obstacle
            u = min(u + 4.0 * dt, retreat)
            d += (u - v) * dt
            lowest = min(lowest, d)
            if u >= retreat:
                break
        return lowest

    for v, start in [(0.4, 0.075), (0.4, 0.065), (0.5, 0.09), (0.59, 0.1)]:
        verdict = avoidable_from_rest(rate, v, v_max, a_max, start, d_s)
        assert verdict["retreat_accel"] == pytest.approx(4.0) and verdict["retreat_speed_free"] == pytest.approx(0.6)
        assert verdict["catch_up_distance"] == pytest.approx(v * v / 8.0)
        assert verdict["avoidable_from_rest"] == (closest(start, v) >= d_s - 1e-6), (v, start)
    assert avoidable_from_rest(rate, 0.7, v_max, a_max, 10.0, d_s)["avoidable_from_rest"] is False  # too slow
    leaving = avoidable_from_rest(rate, -0.1, v_max, a_max, 0.06, d_s)
    assert leaving["catch_up_distance"] == 0.0 and leaving["avoidable_from_rest"] is True
    assert avoidable_from_rest(rate, 0.4, v_max, a_max, None, d_s)["avoidable_from_rest"] is None
    assert avoidable_from_rest(np.zeros(3), 0.4, v_max, a_max, 1.0, d_s)["catch_up_distance"] is None  # fixed point
