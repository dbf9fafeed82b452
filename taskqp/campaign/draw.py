"""Drawing one episode: robot, method, start configuration, obstacles, tool targets, dt and duration.

Episode ``i`` of a campaign with seed ``S`` uses the generator of ``SeedSequence(S, spawn_key=(i,))`` (the
i-th child of ``SeedSequence(S)``): it depends on the seed and the index only, so an episode is the same
whichever worker draws it and whatever ran before. The draw needs the robot (limits, link positions at the
start) and the referee (the obstacles must start outside d_s), both built in the worker.

Obstacles are placed near a drawn point of the arm, at a clearance between d_s and d_i + 0.1 m from it, and
kept only if the referee finds every link farther than d_s + ``START_MARGIN``; a moving obstacle heads at its
episode's drawn speed toward another drawn point of the arm (as the arm stood at the start): one speed per
episode, so that the speed bands of the report hold comparable numbers of episodes. With ``lead_time`` a moving
obstacle starts that many seconds upstream on its path (no extra draw: the episodes are otherwise the same).
Planar robots (the tool cannot leave the plane z = 0) get obstacles and targets in that plane.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

import taskqp as tq

from .config import CampaignConfig
from .referee import Referee

#: Obstacles start at least this far (m) beyond d_s from every link.
START_MARGIN = 0.01
#: Placement attempts per obstacle before it is left out (the episode records how many were placed).
PLACEMENT_TRIES = 30
#: Joint-range margin of the start configuration, rad.
START_LIMIT_MARGIN = 0.1


@dataclass
class EpisodeSpec:
    """Everything one episode needs, as numbers and names (SI units): what a replay redraws."""

    index: int
    seed: int
    robot: str
    method: str
    dt: float
    duration: float
    q0: np.ndarray
    planar: bool
    target_offsets: dict[str, np.ndarray]     # tool frame -> displacement of its target over the move, m
    move_time: float                          # s, the targets move over [0, move_time] (minimum-jerk)
    obstacles: list[dict[str, Any]] = field(default_factory=list)  # kind, name, sizes, position, rotation, velocity
    obstacles_requested: int = 0

    @property
    def steps(self) -> int:
        return round(self.duration / self.dt) + 1

    @property
    def max_speed(self) -> float:
        """Speed of the fastest obstacle, m/s (0 when all are static)."""
        return max((float(np.linalg.norm(o["velocity"])) for o in self.obstacles), default=0.0)

    def summary(self) -> dict[str, Any]:
        """The drawn values that go into the episode's results row."""
        kinds: dict[str, int] = {}
        for o in self.obstacles:
            kinds[o["kind"]] = kinds.get(o["kind"], 0) + 1
        return {"index": self.index, "seed": self.seed, "robot": self.robot, "method": self.method,
                "dt": self.dt, "duration": self.duration, "steps_planned": self.steps,
                "obstacles": len(self.obstacles), "obstacles_requested": self.obstacles_requested,
                "obstacle_kinds": kinds, "moving": sum(bool(np.any(o["velocity"])) for o in self.obstacles),
                "max_speed": self.max_speed,
                "target_distance": max(float(np.linalg.norm(v)) for v in self.target_offsets.values())}


def episode_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of episode ``index``: SeedSequence(seed) spawn child ``index``."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(int(index),)))


def is_planar(robot: tq.Robot, q: np.ndarray) -> bool:
    """True when no tool can move along z at ``q`` (the planar arms): their tasks and obstacles stay in z = 0."""
    state = tq.State(robot, q)
    return all(np.abs(state.frame_jacobian(f)[2]).max() < 1e-12 for f in robot.end_effectors)


def draw_episode(config: CampaignConfig, seed: int, index: int, robot: tq.Robot) -> EpisodeSpec:
    """Draw episode ``index`` of the campaign ``(config, seed)``; ``robot`` is ``tq.load_robot`` of the drawn
    name (see ``draw_robot_name``, which uses the same generator first)."""
    rng = episode_rng(seed, index)
    name = str(rng.choice(list(config.robots)))
    if name != robot.name:
        raise tq.InvalidInputError(f"draw_episode: episode {index} draws robot {name!r}, received {robot.name!r}")
    method = str(rng.choice(list(config.methods)))
    dt = float(rng.uniform(*config.dt))
    duration = float(rng.uniform(*config.duration))
    q0 = robot.random_configuration(rng, margin=START_LIMIT_MARGIN)
    planar = is_planar(robot, q0)
    offsets = {frame: _direction(rng, planar) * rng.uniform(*config.target_distance) for frame in robot.end_effectors}
    move_time = float(rng.uniform(0.5, 0.9) * duration)
    requested = int(rng.integers(config.obstacles[0], config.obstacles[1] + 1))
    speed = float(rng.uniform(*config.speed))
    state = tq.State(robot, q0)
    obstacles = []
    for k in range(requested):
        spec = _place_obstacle(config, rng, robot, state, q0, planar, speed, f"{k}")
        if spec is not None:
            obstacles.append(spec)
    return EpisodeSpec(int(index), int(seed), name, method, dt, duration, q0, planar, offsets, move_time, obstacles,
                       requested)


def draw_robot_name(config: CampaignConfig, seed: int, index: int) -> str:
    """The robot episode ``index`` draws (its first draw), so a worker can load it before the full draw."""
    return str(episode_rng(seed, index).choice(list(config.robots)))


def build_obstacle(spec: dict[str, Any]) -> tq.Obstacle:
    """The taskqp obstacle of one drawn spec, at its start position."""
    kind, name, position = spec["kind"], spec["name"], spec["position"]
    if kind == "sphere":
        return tq.Sphere(spec["radius"], position, name=name)
    if kind == "capsule":
        return tq.Capsule(spec["radius"], spec["length"], position, rotation=spec["rotation"], name=name)
    if kind == "box":
        return tq.Box(spec["size"], position, rotation=spec["rotation"], name=name)
    if kind == "pointcloud":
        return tq.PointCloud(position + spec["offsets"], radius=spec["radius"], name=name)
    raise tq.InvalidInputError(f"unknown obstacle kind {kind!r}; valid kinds: sphere, capsule, box, pointcloud")


# -- helpers ---------------------------------------------------------------------------------------------------
def _direction(rng: np.random.Generator, planar: bool) -> np.ndarray:
    """A uniformly drawn unit vector (in the xy plane when ``planar``)."""
    if planar:
        angle = rng.uniform(0.0, 2.0 * np.pi)
        return np.array([np.cos(angle), np.sin(angle), 0.0])
    v = rng.normal(size=3)
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _rotation(rng: np.random.Generator, planar: bool) -> np.ndarray:
    """A uniformly drawn rotation (about z only when ``planar``)."""
    if planar:
        a = rng.uniform(0.0, 2.0 * np.pi)
        return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    quaternion = rng.normal(size=4)
    w, x, y, z = quaternion / np.linalg.norm(quaternion)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _arm_point(rng: np.random.Generator, robot: tq.Robot, state: tq.State) -> np.ndarray:
    """A point drawn on the axis of a drawn collision shape of a moving link, world frame, m."""
    shapes = [s for s in robot.links if s.joint > 0] or list(robot.links)
    shape = shapes[int(rng.integers(len(shapes)))]
    placement = state.data.oMi[shape.joint]
    s = rng.uniform()
    return placement.act((1.0 - s) * shape.a_local + s * shape.b_local)


def _shape(rng: np.random.Generator, kind: str, planar: bool) -> tuple[dict[str, Any], float]:
    """Sizes of one obstacle (m) and the radius of a ball around its centre that holds it."""
    if kind == "sphere":
        r = rng.uniform(0.03, 0.15)
        return {"radius": r}, r
    if kind == "capsule":
        r, length = rng.uniform(0.02, 0.08), rng.uniform(0.1, 0.4)
        return {"radius": r, "length": length, "rotation": _rotation(rng, planar)}, r + length / 2
    if kind == "box":
        size = rng.uniform(0.05, 0.3, size=3)
        return {"size": size, "rotation": _rotation(rng, planar)}, float(np.linalg.norm(size) / 2)
    count = int(rng.integers(8, 31))
    spread, radius = rng.uniform(0.03, 0.12), rng.uniform(0.005, 0.02)
    offsets = np.array([_direction(rng, planar) * spread * rng.uniform() ** (1 / 3) for _ in range(count)])
    return {"radius": radius, "offsets": offsets}, spread + radius


def _place_obstacle(config: CampaignConfig, rng: np.random.Generator, robot: tq.Robot, state: tq.State,
                    q0: np.ndarray, planar: bool, speed: float, name: str) -> dict[str, Any] | None:
    """One obstacle near the arm, outside d_s + START_MARGIN of every link; None after PLACEMENT_TRIES."""
    kind = str(rng.choice(list(config.kinds)))
    sizes, extent = _shape(rng, kind, planar)
    if rng.uniform() < config.static_fraction:
        speed = 0.0
    for _ in range(PLACEMENT_TRIES):
        anchor = _arm_point(rng, robot, state)
        clearance = rng.uniform(config.d_s + 2 * START_MARGIN, config.d_i + 0.1)
        position = anchor + _direction(rng, planar) * (clearance + extent)
        if planar:
            position[2] = 0.0
        spec = {"kind": kind, "name": f"{kind}{name}", "position": position, **sizes}
        if Referee(robot, [build_obstacle(spec)]).judge(q0).min_distance > config.d_s + START_MARGIN:
            aim = _arm_point(rng, robot, state)
            heading = aim - position
            if planar:
                heading[2] = 0.0
            spec["velocity"] = speed * heading / max(float(np.linalg.norm(heading)), 1e-12)
            if config.lead_time > 0.0 and speed > 0.0:  # start upstream when that start is clear of the arm too
                upstream = {**spec, "position": position - spec["velocity"] * config.lead_time}
                if Referee(robot, [build_obstacle(upstream)]).judge(q0).min_distance > config.d_s + START_MARGIN:
                    spec = upstream
            return spec
    return None
