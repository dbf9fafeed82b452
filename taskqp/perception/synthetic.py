"""A synthetic human arm (shoulder, elbow, wrist, hand) reaching along a path, seen by a depth camera, and
the camera pose helper ``look_at``."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._checks import as_vector, positive
from ..exceptions import InvalidInputError
from .calibration import as_rotation_translation
from .streams import KINDS, HumanFrame, HumanStream


# --------------------------------------------------------------------------- synthetic human arm
def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> pin.SE3:
    """Pose (camera → base) of a camera at ``eye`` (m) looking at ``target`` (m): optical axis +z, image x to the
    right and y down (the usual depth-camera convention)."""
    eye = as_vector(eye, 3, "look_at eye")
    z = as_vector(target, 3, "look_at target") - eye
    if np.linalg.norm(z) < 1e-9:
        raise InvalidInputError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    x = np.cross(z, as_vector(up, 3, "look_at up"))
    if np.linalg.norm(x) < 1e-9:
        raise InvalidInputError("look_at: the viewing direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return pin.SE3(np.column_stack([x, y, z]), eye)


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else fallback


def _perpendicular_unit(axis: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """Unit vector perpendicular to ``axis`` closest to ``hint`` (deterministic when they are parallel)."""
    a = _unit(axis, np.array([0.0, 0.0, 1.0]))
    for h in (hint, np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, 0.0])):
        p = h - np.dot(h, a) * a
        if np.linalg.norm(p) > 1e-6:
            return p / np.linalg.norm(p)
    return np.array([0.0, 1.0, 0.0])  # pragma: no cover


def arm_skeleton(shoulder: np.ndarray, wrist: np.ndarray, lengths: np.ndarray, elbow_pole: np.ndarray
                 ) -> np.ndarray:
    """Shoulder, elbow, wrist, hand (4, 3) m of a two-link arm whose wrist is put at ``wrist`` (clamped to the
    reachable shell), the elbow bent towards ``elbow_pole``, the hand ``lengths[2]`` beyond the wrist along
    the forearm."""
    upper, fore, hand = (float(v) for v in lengths)
    d = wrist - shoulder
    dist = float(np.linalg.norm(d))
    u = _unit(d, np.array([1.0, 0.0, 0.0]))
    dist = float(np.clip(dist, abs(upper - fore) + 1e-6, upper + fore - 1e-6))
    w = shoulder + dist * u
    cos_a = (upper ** 2 + dist ** 2 - fore ** 2) / (2.0 * upper * dist)
    cos_a = float(np.clip(cos_a, -1.0, 1.0))
    pole = _perpendicular_unit(u, elbow_pole)
    elbow = shoulder + upper * (cos_a * u + np.sqrt(1.0 - cos_a ** 2) * pole)
    tip = w + hand * _unit(w - elbow, u)
    return np.vstack([shoulder, elbow, w, tip])


def synthetic_human_arm(keyframes: Sequence[tuple[float, ArrayLike]], shoulder: ArrayLike,
                        camera_to_base: pin.SE3 | np.ndarray | tuple[np.ndarray, np.ndarray] | None = None,
                        rate: float = 30.0, kind: str = "skeleton", noise: float = 0.0,
                        lengths: ArrayLike = (0.30, 0.27, 0.08), elbow_pole: ArrayLike = (0.0, 0.0, -1.0),
                        n_cloud: int = 48, cloud_surface: float = 0.04, duration: float | None = None,
                        seed: int = 0) -> HumanStream:
    """A human arm reaching along a path, as camera frames stamped at ``rate`` Hz from t = 0.

    ``keyframes``: ``[(t_k (s), wrist position (3,) m, base frame), ...]`` with increasing t_k; between two
    keyframes the wrist moves on a straight line with a minimum-jerk profile (at rest at every keyframe; two
    equal positions hold still). ``shoulder`` (m, base frame) is fixed; ``lengths`` = upper arm, forearm, hand
    (m); the elbow bends towards ``elbow_pole``. ``kind="skeleton"``: 4 points per frame (shoulder, elbow,
    wrist, hand, see ``ARM_JOINTS``); ``kind="cloud"``: ``n_cloud`` points on the arm's surface at
    ``cloud_surface`` m from the bones, at fixed places on the arm (point i is the same skin point in every
    frame). Points are expressed in the camera frame of ``camera_to_base`` (camera → base; identity by default)
    plus Gaussian ``noise`` (m, standard deviation per coordinate). ``duration`` (s) defaults to the last
    keyframe's time.
    """
    if kind not in KINDS:
        raise InvalidInputError(f"synthetic_human_arm: kind must be one of {', '.join(KINDS)}, received {kind!r}")
    if len(keyframes) < 1:
        raise InvalidInputError("synthetic_human_arm: give at least one keyframe (t, wrist position)")
    times = np.array([float(k[0]) for k in keyframes])
    wrists = np.array([as_vector(k[1], 3, f"synthetic_human_arm keyframe {i} position")
                       for i, k in enumerate(keyframes)])
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
        raise InvalidInputError(f"synthetic_human_arm: keyframe times must be finite and increasing, received {times}")
    S = as_vector(shoulder, 3, "synthetic_human_arm shoulder")
    pole = as_vector(elbow_pole, 3, "synthetic_human_arm elbow_pole")
    segments = as_vector(lengths, 3, "synthetic_human_arm lengths (upper arm, forearm, hand)")
    if np.any(segments <= 0):
        raise InvalidInputError(f"synthetic_human_arm: lengths must be > 0 m, received {segments}")
    rate = positive(rate, "synthetic_human_arm rate")
    noise = positive(noise, "synthetic_human_arm noise", allow_zero=True)
    R, t_cam = (np.eye(3), np.zeros(3)) if camera_to_base is None else as_rotation_translation(camera_to_base)
    end = times[-1] if duration is None else positive(duration, "synthetic_human_arm duration")
    rng = np.random.default_rng(seed)
    if kind == "cloud":
        if int(n_cloud) < 1:
            raise InvalidInputError(f"synthetic_human_arm: n_cloud must be >= 1, received {n_cloud}")
        share = np.maximum(1, np.round(int(n_cloud) * segments / segments.sum()).astype(int))
        share[np.argmax(share)] += int(n_cloud) - share.sum()
        bone = np.repeat(np.arange(3), share)
        along = rng.uniform(0.0, 1.0, bone.size)
        around = rng.uniform(0.0, 2.0 * np.pi, bone.size)
    frames = []
    for k in range(int(np.floor(end * rate + 1e-9)) + 1):
        t = k / rate
        wrist = _wrist_at(t, times, wrists)
        joints = arm_skeleton(S, wrist, segments, pole)
        if kind == "skeleton":
            pts = joints
        else:
            pts = np.empty((bone.size, 3))
            for b in range(3):
                sel = bone == b
                a, c = joints[b], joints[b + 1]
                e1 = _perpendicular_unit(c - a, pole)
                e2 = np.cross(_unit(c - a, np.array([0.0, 0.0, 1.0])), e1)
                pts[sel] = (a + along[sel, None] * (c - a)
                            + cloud_surface * (np.cos(around[sel, None]) * e1 + np.sin(around[sel, None]) * e2))
        cam = (pts - t_cam) @ R  # R^T (p − t), row-wise
        if noise > 0:
            cam = cam + rng.normal(0.0, noise, cam.shape)
        frames.append(HumanFrame(t, cam, kind))
    return HumanStream(frames)


def _wrist_at(t: float, times: np.ndarray, wrists: np.ndarray) -> np.ndarray:
    if t <= times[0]:
        return wrists[0].copy()
    if t >= times[-1]:
        return wrists[-1].copy()
    k = int(np.searchsorted(times, t, side="right")) - 1
    s = _min_jerk((t - times[k]) / (times[k + 1] - times[k]))
    return wrists[k] + s * (wrists[k + 1] - wrists[k])
