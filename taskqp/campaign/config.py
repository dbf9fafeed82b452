"""What a campaign draws from: the robots, methods and ranges of one run, validated once (SI units).

A ``CampaignConfig`` is plain data (names and numbers): it is what the runner sends to the Dask workers with
each episode index, and its ``fingerprint`` ties a results file to the settings that produced it.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any

from ..constraints.collision import MAX_LOOKAHEAD
from ..exceptions import InvalidInputError

#: The methods a campaign can run: QPs with hard limits and collision constraints, closed forms with avoidance.
QP_METHODS = ("hqp", "wqp")
CLOSED_FORM_METHODS = ("ex", "ap", "primary", "smooth")
CAMPAIGN_METHODS = QP_METHODS + CLOSED_FORM_METHODS
DEFAULT_ROBOTS = ("planar5", "lwr", "dual_lwr")
OBSTACLE_KINDS = ("sphere", "capsule", "box", "pointcloud")

#: Bounds beyond which a number is refused as absurd (a typo rather than an experiment).
MAX_SPEED = 20.0      # m/s
MAX_DT = 0.1          # s
MAX_DURATION = 60.0   # s
MAX_OBSTACLES = 50
MAX_REACTION_TIME = 1.0  # s
MAX_LEAD_TIME = 10.0  # s


@dataclass(frozen=True)
class CampaignConfig:
    """The distributions of one campaign; every episode is drawn from these with its own generator.

    Ranges are ``(low, high)`` and drawn uniformly. ``speed`` (m/s) is the speed of a moving obstacle,
    ``static_fraction`` the probability that an obstacle stays still. ``d_s`` (m) is the safety distance of the
    collision constraint and the breach threshold of the referee for every method; ``d_m``/``d_i`` (m) are the
    avoidance task's critical and influence distances. ``accel_limit`` (rad/s²) is used for the robots that
    carry no acceleration limits of their own (``AccelerationLimits`` of the QP methods, and the referee's
    peak-acceleration check). ``reaction_time`` (s, 0 = off) is ``CollisionConstraint(reaction_time=...)`` of
    the QP methods: d_s and d_i grow with the approach speed and the arm's braking distance; ``lookahead`` (s,
    horizons, empty = off) is ``CollisionConstraint(lookahead=...)`` of the QP methods: rows at the moving
    obstacles' predicted positions. ``lead_time`` (s,
    0 = off) starts every moving obstacle that many seconds upstream on its path (its drawn place reached after
    ``lead_time``), so that it comes from outside the protective distance instead of appearing inside it.
    ``closed_form_limits`` runs the closed forms with ``scale_to_limits`` and the previous command (every command
    within the velocity and acceleration limits) instead of the paper's unlimited commands.
    """

    robots: tuple[str, ...] = DEFAULT_ROBOTS
    methods: tuple[str, ...] = CAMPAIGN_METHODS
    speed: tuple[float, float] = (0.1, 1.5)
    static_fraction: float = 0.25
    dt: tuple[float, float] = (0.001, 0.005)
    duration: tuple[float, float] = (1.0, 3.0)
    obstacles: tuple[int, int] = (1, 10)
    target_distance: tuple[float, float] = (0.1, 0.4)
    d_s: float = 0.05
    d_m: float = 0.2
    d_i: float = 0.4
    accel_limit: float = 50.0
    reaction_time: float = 0.0
    lead_time: float = 0.0
    closed_form_limits: bool = False
    lookahead: tuple[float, ...] = ()
    kinds: tuple[str, ...] = field(default=OBSTACLE_KINDS)

    def __post_init__(self) -> None:
        if not self.robots:
            raise InvalidInputError("campaign: robots is empty; give at least one robot name")
        bad = [m for m in self.methods if m not in CAMPAIGN_METHODS]
        if bad or not self.methods:
            raise InvalidInputError(f"campaign: unknown method(s) {', '.join(bad) or '(none given)'}; valid methods: "
                                    f"{', '.join(CAMPAIGN_METHODS)}")
        bad = [k for k in self.kinds if k not in OBSTACLE_KINDS]
        if bad or not self.kinds:
            raise InvalidInputError(f"campaign: unknown obstacle kind(s) {', '.join(bad) or '(none given)'}; "
                                    f"valid kinds: {', '.join(OBSTACLE_KINDS)}")
        _range(self.speed, "speed", 0.0, MAX_SPEED, "m/s", allow_zero=True)
        _range(self.dt, "dt", 0.0, MAX_DT, "s")
        _range(self.duration, "duration", 0.0, MAX_DURATION, "s")
        _range(self.target_distance, "target_distance", 0.0, 2.0, "m", allow_zero=True)
        low, high = self.obstacles
        if not (isinstance(low, int) and isinstance(high, int) and 1 <= low <= high <= MAX_OBSTACLES):
            raise InvalidInputError(f"campaign: obstacles must be whole numbers 1 <= low <= high <= {MAX_OBSTACLES}, "
                                    f"received {self.obstacles}")
        if not 0.0 <= self.static_fraction <= 1.0:
            raise InvalidInputError(f"campaign: static_fraction must lie in [0, 1], received {self.static_fraction}")
        if not 0.0 < self.d_s < self.d_m < self.d_i:
            raise InvalidInputError(f"campaign: distances must satisfy 0 < d_s < d_m < d_i (m), received d_s="
                                    f"{self.d_s}, d_m={self.d_m}, d_i={self.d_i}")
        if not (math.isfinite(self.accel_limit) and self.accel_limit > 0):
            raise InvalidInputError(f"campaign: accel_limit must be a positive number of rad/s², received "
                                    f"{self.accel_limit}")

        if not (math.isfinite(self.reaction_time) and 0.0 <= self.reaction_time <= MAX_REACTION_TIME):
            raise InvalidInputError(f"campaign: reaction_time must lie in [0, {MAX_REACTION_TIME:g}] s, received "
                                    f"{self.reaction_time}")

        if not (math.isfinite(self.lead_time) and 0.0 <= self.lead_time <= MAX_LEAD_TIME):
            raise InvalidInputError(f"campaign: lead_time must lie in [0, {MAX_LEAD_TIME:g}] s, received "
                                    f"{self.lead_time}")

        horizons = tuple(self.lookahead)
        if not all(isinstance(h, (int, float)) and math.isfinite(h) and 0.0 < h <= MAX_LOOKAHEAD for h in horizons):
            raise InvalidInputError(f"campaign: lookahead horizons must lie in (0, {MAX_LOOKAHEAD:g}] s, received "
                                    f"{self.lookahead}")

        if not isinstance(self.closed_form_limits, bool):
            raise InvalidInputError(f"campaign: closed_form_limits must be True or False, received "
                                    f"{self.closed_form_limits!r}")

    def to_dict(self) -> dict:
        """The settings as JSON-ready data (lists for the ranges; ``lead_time``, ``closed_form_limits`` and
        ``lookahead`` only when set, so that the fingerprints of earlier results files stay valid)."""
        data = json.loads(json.dumps(asdict(self)))
        if not self.lead_time:
            data.pop("lead_time")
        if not self.closed_form_limits:
            data.pop("closed_form_limits")
        if not self.lookahead:
            data.pop("lookahead")
        return data

    @classmethod
    def from_dict(cls, data: dict) -> CampaignConfig:
        """The inverse of ``to_dict``."""
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return cls(**fields)

    def fingerprint(self, seed: int) -> str:
        """A short hash of the settings and the seed: rows of a results file carry it, resume checks it."""
        text = json.dumps({"seed": int(seed), **self.to_dict()}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _range(values: tuple[float, float], name: str, low: float, high: float, unit: str,
           allow_zero: bool = False) -> None:
    """A (low, high) range of finite numbers inside the accepted bounds, else InvalidInputError."""
    a, b = (float(v) for v in values)
    lower_ok = a >= low if allow_zero else a > low
    if not (math.isfinite(a) and math.isfinite(b) and lower_ok and a <= b <= high):
        relation = ">=" if allow_zero else ">"
        raise InvalidInputError(f"campaign: {name} range must satisfy {relation} {low:g} {unit}, low <= high <= "
                                f"{high:g} {unit}; received {values}")
