"""A cold cache compiles in two processes: a kernel compiled and cached by one process is loaded, not compiled
again, by a caller compiled in another; and the first use starts a second process that compiles ``hqp_run``
while the first compiles the rest, then waits for it and counts that wait as compile time."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# prints the taskqp kernels this process compiled itself (numba's compile events), then a JSON line
LISTENER = """
import json, sys
from numba.core import event
compiled = []
class Listener(event.Listener):
    def on_start(self, ev): pass
    def on_end(self, ev):
        function = ev.data["dispatcher"].py_func
        if function.__module__.startswith("taskqp."):
            compiled.append(function.__name__)
event.register("numba:compile", Listener())
"""

CALLEE = LISTENER + """
import numpy as np
from taskqp.solvers._small_linalg import cholesky_in_place
A = np.array([[4.0, 2.0], [2.0, 3.0]])
assert cholesky_in_place(A, 2)
print(json.dumps({"compiled": compiled}))
"""

CALLER = LISTENER + """
import numpy as np
from taskqp.solvers._kernels import _cholesky_solve
H, b, x = np.array([[4.0, 2.0], [2.0, 3.0]]), np.array([1.0, 2.0]), np.zeros(2)
assert _cholesky_solve(H, b, x)
print(json.dumps({"compiled": compiled, "residual": float(np.abs(H @ x - b).max())}))
"""

QUICK_HQP = LISTENER + """
import numpy as np
import taskqp as tq
from taskqp import _jit
from taskqp.solvers import _kernels
robot = tq.load_robot("planar3")
state = tq.State(robot, robot.q_home)
ee = tq.PositionTask("ee", gain=1.0, axes="xy")
ee.set_target(state.frame_position("ee") + [0.05, 0.02, 0.0])
sol = tq.solve(state, [ee, tq.PostureTask(robot.q_home)], method="hqp", constraints=[tq.JointLimits()], dt=0.01)
print(json.dumps({"compiled": compiled, "status": sol.status, "residual": sol.residuals["position:ee"],
                  "seconds": _jit.compile_seconds(), "kernels": _jit.compiled_kernels(),
                  "first_call": sol.info.get("compile_seconds", 0.0),
                  "one_signature": _kernels.hqp_run.signatures == [_kernels.hqp_run_argument_types()]}))
"""


def _run(program: str, cache: Path, helper: bool) -> tuple[dict, str]:
    """The program's last stdout line (JSON) and its stderr, run with ResourceWarnings shown."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT), TASKQP_COMPILE_HELPER="1" if helper else "0")
    run = subprocess.run([sys.executable, "-W", "always::ResourceWarning", "-c", program], capture_output=True,
                         text=True, env=env, timeout=900)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1]), run.stderr


def test_a_callee_cached_by_one_process_is_loaded_by_a_caller_compiled_in_another(tmp_path):
    first, _ = _run(CALLEE, tmp_path, helper=False)
    assert first["compiled"] == ["cholesky_in_place"]
    second, _ = _run(CALLER, tmp_path, helper=False)
    assert "_cholesky_solve" in second["compiled"] and "cholesky_in_place" not in second["compiled"]
    assert second["residual"] < 1e-12


def test_first_use_compiles_hqp_run_in_a_second_process_and_counts_the_wait(tmp_path):
    out, stderr = _run(QUICK_HQP, tmp_path, helper=True)
    assert out["status"] == "ok" and out["residual"] < 1e-6
    # hqp_run (and its callees) came from the helper through the cache: this process compiled none of them
    assert "hqp_run" not in out["compiled"] and "small_svd" not in out["compiled"], out["compiled"]
    assert out["one_signature"], "the library called hqp_run with other types than the helper compiled"
    # the kernels counted include the helper's, and the first call's compile time includes the wait for it
    assert out["kernels"] > len(out["compiled"]), stderr
    assert out["first_call"] > 0.0 and out["seconds"] >= out["first_call"]
    lines = [line for line in stderr.splitlines() if line.startswith("taskqp:")]
    assert len(lines) == 2 and "by a second process at the same time" in lines[1], stderr
    assert "ResourceWarning" not in stderr, "the helper's pipe was left open"
