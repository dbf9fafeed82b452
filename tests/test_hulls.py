"""Convex hulls of mesh links: the compiled GJK against coal, the containing capsules, convex decompositions."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull

import taskqp as tq
from taskqp.geometry import convex_kernels as ck
from taskqp.geometry import hulls


def _coal_hull(points: np.ndarray) -> coal.ConvexBase:
    mesh = coal.BVHModelOBBRSS()
    mesh.beginModel(0, 0)
    mesh.addVertices(points)
    mesh.addTriangles(ConvexHull(points).simplices)
    mesh.endModel()
    mesh.buildConvexRepresentation(False)
    return mesh.convex


def _frame(z: np.ndarray) -> np.ndarray:
    z = z / np.linalg.norm(z)
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def test_gjk_equals_coal_for_every_other_shape():
    """Hull against point, segment, box and hull in random poses: the same distance and closest points as coal
    (to 1e-9 m) whenever coal finds them apart; −1 (touching) only when coal finds them in contact."""
    rng = np.random.default_rng(1)
    part = hulls.convex_part(rng.normal(size=(120, 3)) * [0.05, 0.03, 0.1], True)
    P, start, nb = part.points, part.neighbours_start, part.neighbours
    hull = _coal_hull(P)
    simplex, work, iwork = ck.gjk_workspace()
    out, warm = np.zeros(ck.OUT_SIZE), ck.gjk_memory(1)[0]
    apart = 0
    for trial in range(200):
        R, t = pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.1
        geo_a = np.concatenate([R.ravel(order="F"), t])
        c = t + rng.normal(size=3) * 0.3
        kind = trial % 4
        geo_b = np.zeros(15)
        if kind == 0:
            geo_b[:3], kind_b, shape, tf = c, ck.POINT, coal.Sphere(1e-12), coal.Transform3s(np.eye(3), c)
        elif kind == 1:
            u = rng.normal(size=3) * 0.1
            geo_b[:3], geo_b[3:6], kind_b = c - u / 2, u, ck.SEGMENT
            shape, tf = coal.Capsule(1e-12, float(np.linalg.norm(u))), coal.Transform3s(_frame(u), c)
        elif kind == 2:
            Rb, h = pin.exp3(rng.normal(size=3)), rng.uniform(0.02, 0.1, 3)
            geo_b, kind_b = np.concatenate([c, Rb.ravel(order="F"), h]), ck.BOX
            shape, tf = coal.Box(*(2 * h)), coal.Transform3s(Rb, c)
        else:
            Rb = pin.exp3(rng.normal(size=3))
            geo_b[:12], kind_b = np.concatenate([Rb.ravel(order="F"), c]), ck.HULL
            shape, tf = hull, coal.Transform3s(Rb, c)
        n = (t - c) / np.linalg.norm(t - c)
        d = ck.gjk(ck.HULL, geo_a, 0, len(P), kind_b, geo_b, 0, len(P), P, start, nb, warm, *n, np.inf, simplex,
                   work, iwork, out)
        result = coal.DistanceResult()
        expected = coal.distance(hull, coal.Transform3s(R, t), shape, tf, coal.DistanceRequest(), result)
        if d < 0.0:
            assert expected < 1e-9
            continue
        apart += 1
        assert d == pytest.approx(expected, abs=2e-12 + 1e-9)
        assert np.linalg.norm(out[:3] - out[3:6]) == pytest.approx(d, abs=1e-12)
        if kind != 2:  # box faces can make the closest points non-unique
            assert np.linalg.norm(out[:3] - result.getNearestPoint1()) < 1e-6
    assert apart > 100


def test_early_stop_bounds_the_distance():
    """With stop_above below the distance, GJK answers −2 and a lower bound between stop_above and it."""
    part = hulls.convex_part(np.random.default_rng(2).normal(size=(60, 3)) * 0.05, True)
    simplex, work, iwork = ck.gjk_workspace()
    out, warm = np.zeros(ck.OUT_SIZE), ck.gjk_memory(1)[0]
    geo_a = np.concatenate([np.eye(3).ravel(), np.zeros(3)])
    geo_b = np.zeros(15)
    geo_b[:3] = [0.6, 0.1, 0.0]
    args = (ck.HULL, geo_a, 0, len(part.points), ck.POINT, geo_b, 0, 0, part.points, part.neighbours_start,
            part.neighbours, warm, -1.0, 0.0, 0.0)
    exact = ck.gjk(*args, np.inf, simplex, work, iwork, out)
    assert ck.gjk(*args, 0.3, simplex, work, iwork, out) == -2.0
    assert 0.3 < out[6] <= exact + 1e-12


def test_fitted_capsule_contains_the_points():
    rng = np.random.default_rng(3)
    for scale in ([0.05, 0.05, 0.3], [0.1, 0.1, 0.1], [0.2, 0.02, 0.01]):
        points = rng.normal(size=(300, 3)) * scale
        a, b, radius = hulls.fit_capsule(points)
        ab = b - a
        t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-24), 0.0, 1.0)
        assert np.all(np.linalg.norm(points - (a + t[:, None] * ab), axis=1) <= radius + 1e-12)


def _l_shape_stl(path) -> None:
    """An L-shaped (non-convex) prism: two 0.2 x 0.05 x 0.05 m bars joined at a corner, as an ASCII STL."""
    boxes = [([0.0, 0.0, 0.0], [0.2, 0.05, 0.05]), ([0.0, 0.0, 0.0], [0.05, 0.2, 0.05])]
    lines = ["solid l"]
    for lo, hi in boxes:
        c = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        for f in [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),
                  (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]:
            lines += ["facet normal 0 0 0", "outer loop", *(f"vertex {' '.join(map(str, c[i]))}" for i in f),
                      "endloop", "endfacet"]
    path.write_text("\n".join([*lines, "endsolid l"]))


@pytest.mark.parametrize("mesh", ["hull", "parts"])
def test_non_convex_mesh_is_never_farther(tmp_path, mesh):
    """A non-convex link: its hull (or its parts' hulls) are never farther than coal's distance to the mesh, and
    the parts are closer to the truth than the one hull in the notch of the L."""
    _l_shape_stl(tmp_path / "l.stl")
    urdf = tmp_path / "l.urdf"
    urdf.write_text("""<robot name="l"><link name="base"/><link name="arm"><collision><geometry>
<mesh filename="l.stl"/></geometry></collision></link><joint name="j" type="revolute"><parent link="base"/>
<child link="arm"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
<link name="tip"/><joint name="k" type="revolute"><parent link="arm"/><child link="tip"/><origin xyz="0.2 0 0"/>
<axis xyz="0 1 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/></joint></robot>""")
    robot = tq.Robot.from_urdf(urdf, mesh=mesh, mesh_parts=4)
    assert not any(s.hull.exact for s in robot.links)
    geometry = robot.collision_model.geometryObjects[0].geometry
    notch = np.array([0.1, 0.1, 0.025])  # inside the hull, 5 cm from both bars
    rng = np.random.default_rng(4)
    for centre in [notch, *rng.uniform(-0.2, 0.4, (20, 3))]:
        ball = tq.Sphere(0.01, centre, name="ball")
        state = tq.State(robot, np.zeros(2), tq.Scene([ball]))
        ours = min(cp.distance for cp in state.critical_points())
        truth = coal.distance(geometry, coal.Transform3s(), coal.Sphere(0.01), coal.Transform3s(np.eye(3), centre),
                              coal.DistanceRequest(), coal.DistanceResult())
        if truth > 0.0:
            assert ours <= truth + 1e-9
        if centre is notch:
            notch_distance = ours
    if mesh == "parts":
        assert notch_distance > 0.02  # the parts follow the notch (truth 0.04); the single hull fills it
    else:
        assert notch_distance < 0.0


def test_warm_restart_equals_a_cold_start_along_a_motion():
    """GJK restarted from each pair's last simplex (the control-rate path) gives the distance of a cold start at
    every step of a small motion, for every kind of other shape, and for a memory left by another pair."""
    rng = np.random.default_rng(5)
    part = hulls.convex_part(rng.normal(size=(150, 3)) * [0.05, 0.03, 0.1], True)
    P, start, nb = part.points, part.neighbours_start, part.neighbours
    simplex, work, iwork = ck.gjk_workspace()
    out = np.zeros(ck.OUT_SIZE)
    shapes = [(ck.POINT, np.r_[0.3, 0.1, 0.0, np.zeros(12)]),
              (ck.SEGMENT, np.r_[0.3, -0.1, 0.0, 0.0, 0.2, 0.05, np.zeros(9)]),
              (ck.BOX, np.r_[0.3, 0.0, 0.1, np.eye(3).ravel(order="F"), 0.05, 0.02, 0.03]),
              (ck.HULL, np.r_[np.eye(3).ravel(order="F"), 0.5, 0.0, 0.05, np.zeros(3)])]
    for kind_b, geo_b in shapes:
        warm = ck.gjk_memory(1)[0]
        warm[2:5] = [2, len(P) + 5, 0]  # stale memory (an id this hull lacks): a cold start, not a wrong answer
        for step in range(40):
            R = pin.exp3(np.array([0.0, 0.02, 0.01]) * step)
            geo_a = np.concatenate([R.ravel(order="F"), [0.002 * step, 0.0, 0.0]])
            args = (ck.HULL, geo_a, 0, len(P), kind_b, geo_b, 0, len(P), P, start, nb)
            warm_d = ck.gjk(*args, warm, 1.0, 0.0, 0.0, np.inf, simplex, work, iwork, out)
            cold_d = ck.gjk(*args, ck.gjk_memory(1)[0], 1.0, 0.0, 0.0, np.inf, simplex, work, iwork, out)
            assert cold_d > 0.0, (kind_b, step)
            assert warm_d == pytest.approx(cold_d, abs=1e-12), (kind_b, step)
        assert warm[2] > 0  # a simplex is remembered


def test_simplex_restart_equals_a_cold_gjk_along_a_motion():
    """The hull–point restart from a pair's last vertex or edge (the control-rate path of the hull rows): whenever
    it answers, the distance and closest point of a cold GJK; along slow motions it answers on most steps, from
    vertices and from edges, and it refuses a memory whose ids this hull lacks."""
    rng = np.random.default_rng(6)
    part = hulls.convex_part(rng.normal(size=(150, 3)) * [0.05, 0.03, 0.1], True)
    P, start, nb = part.points, part.neighbours_start, part.neighbours
    simplex, work, iwork = ck.gjk_workspace()
    out, cold_out = np.zeros(ck.OUT_SIZE), np.zeros(ck.OUT_SIZE)
    answered, steps, sizes = 0, 0, set()
    for target in rng.normal(size=(8, 3)) * np.repeat([0.15, 0.5], 4)[:, None]:  # near: edges; far: vertices
        warm = ck.gjk_memory(1)[0]
        for step in range(30):
            R = pin.exp3(np.array([0.01, 0.02, -0.01]) * step)
            geo_a = np.concatenate([R.ravel(order="F"), [0.001 * step, 0.0, 0.0]])
            p = target + np.array([0.0, 0.002, 0.001]) * step
            geo_b = np.r_[p, np.zeros(12)]
            size = int(warm[2])
            d = ck.simplex_restart(geo_a, 0, len(P), P, start, nb, warm, *p, out)
            cold = ck.gjk(ck.HULL, geo_a, 0, len(P), ck.POINT, geo_b, 0, 0, P, start, nb, ck.gjk_memory(1)[0],
                          1.0, 0.0, 0.0, np.inf, simplex, work, iwork, cold_out)
            assert cold > 0.0
            steps += 1
            if d < 0.0:  # refused: GJK runs from the memory, as in the hull rows
                ck.gjk(ck.HULL, geo_a, 0, len(P), ck.POINT, geo_b, 0, 0, P, start, nb, warm, 1.0, 0.0, 0.0, np.inf,
                       simplex, work, iwork, out)
                continue
            answered += 1
            sizes.add(size)
            assert d == pytest.approx(cold, abs=1e-11)
            assert np.linalg.norm(out[:3] - cold_out[:3]) < 1e-6
            assert np.array_equal(out[3:6], p)
    assert answered > steps / 2 and sizes == {1, 2}, (answered, steps, sizes)
    stale = ck.gjk_memory(1)[0]
    stale[2:5] = [1, len(P) + 5, 0]
    assert ck.simplex_restart(geo_a, 0, len(P), P, start, nb, stale, *p, out) == -1.0
