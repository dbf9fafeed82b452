"""The core solves without the optional extras, and a feature whose extra is missing names the extra to install.

A missing package is made missing the way Python itself supports: ``sys.modules[name] = None`` makes every
``import name`` fail with ImportError, in a fresh interpreter."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _python(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path,
                          timeout=300)


def test_core_solves_without_the_viz_extra(tmp_path):
    run = _python("import sys\nfor m in ('meshcat', 'matplotlib'): sys.modules[m] = None\n"
                  "import taskqp as tq\n"
                  "robot = tq.load_robot('planar5'); state = tq.State(robot, robot.q_home)\n"
                  "ee = tq.PositionTask('ee', axes='xy')\n"
                  "ee.set_target(state.frame_position('ee') + [0.0, 0.05, 0.0])\n"
                  "sol = tq.solve(state, [ee, tq.PostureTask(robot.q_home)], method='hqp',"
                  " constraints=[tq.VelocityLimits()], dt=0.001)\n"
                  "print(sol.status)\n", tmp_path)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "ok"


def test_missing_viz_extra_is_named(tmp_path):
    run = _python("import sys\nsys.modules['meshcat'] = None\nimport taskqp\n"
                  "try:\n    import taskqp.viz\nexcept taskqp.BackendNotInstalledError as exc:\n    print(exc)\n",
                  tmp_path)
    assert run.returncode == 0, run.stderr
    assert "meshcat" in run.stdout and "pip install 'taskqp[viz]'" in run.stdout


def test_demo_without_the_viz_extra_fails_with_the_extra_named(tmp_path):
    argv = ["demo", "planar5-line", "--duration", "0.01", "--methods", "dls", "--out", str(tmp_path)]
    code = f"import sys\nsys.modules['matplotlib'] = None\nfrom taskqp.cli import main\nsys.exit(main({argv!r}))\n"
    run = _python(code, tmp_path)
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert "BackendNotInstalledError" in run.stderr and "taskqp[viz]" in run.stderr
    assert "| dls |" not in run.stdout, "the simulation ran before the missing extra was found"
