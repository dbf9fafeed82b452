"""A first run explains itself: one line when the kernels compile, their compile time at exit, and a cache that
moves to the user's cache folder when the package folder is read-only (as in a system or container install)."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from taskqp._jit import ANNOUNCEMENT

ROOT = Path(__file__).resolve().parent.parent
# one small real kernel: the rotation error of a FrameTask (log3 of R_d R^T through a quaternion)
PROGRAM = """
import numpy as np
from taskqp.tasks._frame_kernel import rotation_log
out = np.zeros(3)
placement = np.zeros(12); placement[[0, 4, 8]] = 1.0
rotation_log(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), placement, out, 0)
print(repr(out.tolist()))
"""


def _read_only_copy(tmp_path: Path) -> Path:
    """taskqp's sources copied without caches; returns the folder to put on PYTHONPATH."""
    site = tmp_path / "site"
    shutil.copytree(ROOT / "taskqp", site / "taskqp", ignore=shutil.ignore_patterns("__pycache__"))
    return site


def _run(site: Path, home: Path, read_only: bool) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_") and k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(site), HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))
    command = [sys.executable, "-c", PROGRAM]
    if read_only and os.geteuid() == 0:
        # root writes through file modes: make the package folder a read-only mount in a private mount namespace
        if shutil.which("unshare") is None:
            pytest.fail("running as root needs util-linux's unshare to make a read-only folder")
        package = site / "taskqp"
        script = (f'mount --bind "{package}" "{package}" && mount -o remount,bind,ro "{package}" && '
                  'exec "$@"')
        command = ["unshare", "-m", "sh", "-c", script, "sh", *command]
    elif read_only:
        for folder, _, _ in os.walk(site / "taskqp"):
            os.chmod(folder, 0o555)
    return subprocess.run(command, capture_output=True, text=True, env=env, cwd=home, timeout=600)


def test_read_only_package_compiles_to_the_user_cache_and_says_so(tmp_path):
    site, home = _read_only_copy(tmp_path), tmp_path / "home"
    home.mkdir()
    first = _run(site, home, read_only=True)
    assert first.returncode == 0, first.stderr
    angle = ast.literal_eval(first.stdout.strip())  # a rotation of +90° about z
    assert abs(angle[2] - 1.5707963267948966) < 1e-12 and abs(angle[0]) < 1e-12
    lines = [line for line in first.stderr.splitlines() if line.startswith("taskqp:")]
    assert lines[0] == ANNOUNCEMENT and len(lines) == 2, first.stderr
    assert " s, cached in " in lines[1] and str(home / ".cache" / "numba") in lines[1], lines[1]
    cached = list((home / ".cache" / "numba").rglob("_frame_kernel.rotation_log-*.nbi"))
    assert cached, "the kernel was not cached in the user's cache folder"
    assert not list((site / "taskqp").rglob("*.nbi")), "a cache file was written into the read-only package"
    # the second run loads the kernel: no compile, so no line at all
    second = _run(site, home, read_only=True)
    assert second.returncode == 0 and second.stdout == first.stdout
    assert "taskqp:" not in second.stderr, second.stderr


def test_writable_package_keeps_its_cache_beside_the_sources(tmp_path):
    site, home = _read_only_copy(tmp_path), tmp_path / "home"
    home.mkdir()
    run = _run(site, home, read_only=False)
    assert run.returncode == 0, run.stderr
    assert list((site / "taskqp" / "tasks" / "__pycache__").glob("_frame_kernel.rotation_log-*.nbi"))
    assert not (home / ".cache" / "numba").exists()
