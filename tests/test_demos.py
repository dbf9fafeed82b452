"""Every demo script runs headless on a short horizon, exits 0 and writes the files it announces."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DEMOS = ROOT / "demos"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _three(prefix: str, methods: tuple[str, ...], arm: bool = True) -> list[str]:
    files = [f"{prefix}_{m}_three_panel.png" for m in methods]
    files += [f"{prefix}_{m}_arm.png" for m in methods] if arm else []
    return [*files, f"{prefix}_comparison.png"]


EXPECTED = {
    "planar5_line": _three("planar5_line", ("ex", "ap", "dls")),
    "planar5_onpath": _three("planar5_onpath", ("primary", "smooth", "hqp")),
    "planar4_priorities": ["planar4_priorities_errors.png", "planar4_priorities_ellipses.png"],
    "planar3_reduced": _three("planar3_reduced", ("dls", "ex", "nullspace")),
    "lwr_moving": [*_three("lwr_moving", ("dls", "ex", "hqp"), arm=False), "lwr_moving_hqp_arm.png",
                   "lwr_moving_hqp.html"],
    "own_robot": ["own_robot_three_panel.png", "own_robot.html"],
}


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"demo_{name}", DEMOS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _check_outputs(out: Path, stdout: str, expected: list[str]) -> None:
    written = {Path(line.split(" ", 1)[1]).name for line in stdout.splitlines() if line.startswith("wrote ")}
    assert written == set(expected), f"announced {sorted(written)}, expected {sorted(expected)}"
    assert {p.name for p in out.iterdir()} == set(expected)
    for name in expected:
        data = (out / name).read_bytes()
        if name.endswith(".png"):
            assert data.startswith(PNG_MAGIC) and len(data) > 5000, name
        else:
            assert b"<html" in data[:2000].lower() and len(data) > 10_000, name


def test_every_demo_script_is_listed():
    scripts = {p.stem for p in DEMOS.glob("*.py")}
    assert scripts == set(EXPECTED)
    readme = (DEMOS / "README.md").read_text()
    for name in scripts:
        assert f"`{name}.py`" in readme


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_demo_runs_headless_and_writes_its_files(name, tmp_path, capsys):
    module = _load(name)
    assert module.__doc__ and len(module.__doc__.strip().splitlines()) >= 3, "a module docstring saying what it shows"
    assert module.main(["--duration", "0.3", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "[m]" in out, "a result table with units"
    _check_outputs(tmp_path, out, EXPECTED[name])


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_demo_options(name, capsys):
    module = _load(name)
    with pytest.raises(SystemExit) as exc:
        module.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "--duration" in text and "--out" in text
    for bad in ("abc", "-1", "0"):
        with pytest.raises(SystemExit) as exc:
            module.main(["--duration", bad])
        assert exc.value.code == 2
        assert "usage:" in capsys.readouterr().err


def test_demo_as_a_script_without_display(tmp_path):
    """The real command line: a fresh interpreter, no DISPLAY, no matplotlib backend chosen."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND")}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    proc = subprocess.run([sys.executable, str(DEMOS / "planar3_reduced.py"), "--duration", "0.2", "--out",
                           str(tmp_path)], capture_output=True, text=True, env=env, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    _check_outputs(tmp_path, proc.stdout, EXPECTED["planar3_reduced"])
