"""The ``taskqp`` command: JSON of ``compare``, files of ``demo``, exit codes and help texts."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from taskqp.cli import main
from taskqp.scenarios import SCENARIOS, get_scenario

ROOT = Path(__file__).resolve().parent.parent
METRIC_KEYS = {"min_distance", "max_tracking_error", "rms_tracking_error", "max_joint_speed", "max_joint_accel",
               "reached_goal", "stuck", "step_us_median", "max_accel_ratio", "accel_over_limit_steps",
               "chatter_steps"}
COUNT_KEYS = {"accel_over_limit_steps", "chatter_steps"}
OPTIONS = {
    "demo": ["scenario", "--methods", "--duration", "--closed-form-limits", "--out", "--live", "--screenshot",
             "--no-plots", "--no-html"],
    "compare": ["scenario", "--methods", "--duration", "--closed-form-limits", "--json"],
    "bench": ["--quick", "--json", "--steps"],
    "scenarios": [],
    "compile": ["--processes", "--all"],
}


def _strict_json(text: str) -> dict:
    def reject(constant: str) -> None:
        raise ValueError(f"not valid JSON: {constant}")

    return json.loads(text, parse_constant=reject)


def _compare(capsys, *args: str) -> dict:
    assert main(["compare", *args, "--json"]) == 0
    return _strict_json(capsys.readouterr().out)


def test_compare_json_has_the_documented_keys(capsys):
    result = _compare(capsys, "planar5-line", "--duration", "0.3", "--methods", "dls,ex")
    assert set(result) == {"scenario", "params", "methods"}
    assert result["scenario"] == "planar5-line"
    params = result["params"]
    sc = get_scenario("planar5-line")
    assert params["d_m"] == sc.d_m and params["robot"] == sc.robot and params["p1"] == list(sc.p1)
    assert list(result["methods"]) == ["dls", "ex"]
    for name, metrics in result["methods"].items():
        assert set(metrics) == METRIC_KEYS, name
        assert isinstance(metrics["reached_goal"], bool) and isinstance(metrics["stuck"], bool)
        assert all(isinstance(metrics[key], int) and metrics[key] >= 0 for key in COUNT_KEYS), name
        for key in METRIC_KEYS - {"reached_goal", "stuck"} - COUNT_KEYS:
            assert isinstance(metrics[key], float) and np.isfinite(metrics[key]), (name, key)
        assert metrics["max_tracking_error"] >= metrics["rms_tracking_error"] >= 0.0
        assert metrics["step_us_median"] > 0.0
    # the obstacle of Fig. 2 is far during the first 0.3 s: both methods track the line
    assert result["methods"]["ex"]["max_tracking_error"] < 1e-3


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_runs_through_compare(name, capsys):
    result = _compare(capsys, name, "--duration", "0.2")
    assert result["scenario"] == name
    assert list(result["methods"]) == list(SCENARIOS[name].methods)
    for metrics in result["methods"].values():
        assert set(metrics) == METRIC_KEYS


def test_compare_table_without_json(capsys):
    assert main(["compare", "planar5-line", "--duration", "0.1", "--methods", "ex"]) == 0
    out = capsys.readouterr().out
    assert "min distance [m]" in out and "| ex |" in out and "d_m = 0.2" in out


def test_demo_writes_figures_and_animation(tmp_path, capsys):
    out_dir = tmp_path / "out"
    assert main(["demo", "planar5-line", "--duration", "0.3", "--methods", "ex,hqp", "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    printed = [Path(line.split(" ", 1)[1]) for line in out.splitlines() if line.startswith("wrote ")]
    assert printed and all(p.is_file() and p.stat().st_size > 0 for p in printed)
    names = {p.name for p in printed}
    for method in ("ex", "hqp"):
        assert f"planar5-line_{method}_three_panel.png" in names
        assert f"planar5-line_{method}_arm.png" in names
    assert "planar5-line_comparison.png" in names
    html = [p for p in printed if p.suffix == ".html"]
    assert len(html) == 1 and html[0].parent == out_dir
    assert "<html" in html[0].read_text()[:2000].lower()
    assert {p.name for p in out_dir.iterdir()} == names
    assert "| ex |" in out and "| hqp |" in out


def test_demo_screenshot_is_rendered_by_chromium(tmp_path, capsys):
    assert Path("/usr/bin/chromium").exists(), "headless Chromium (/usr/bin/chromium) is required"
    assert main(["demo", "planar5-line", "--duration", "0.2", "--methods", "ex", "--no-plots", "--screenshot",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    png = tmp_path / "planar5-line_final.png"
    assert f"wrote {png}" in out
    assert png.stat().st_size > 1000
    pixels = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    assert pixels.shape[0] > 100 and pixels.shape[1] > 100
    assert pixels.std() > 5.0, "the screenshot is uniform"
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50, "the screenshot has too few colours to be a scene"


@pytest.mark.parametrize("argv, valid", [
    (["compare", "no-such-scenario", "--json"], list(SCENARIOS)),
    (["demo", "no-such-scenario", "--no-plots", "--no-html"], list(SCENARIOS)),
    (["compare", "planar5-line", "--methods", "ex,bogus", "--json"], list(get_scenario("planar5-line").methods)),
    (["demo", "planar3-reduced", "--methods", "hqp", "--no-plots", "--no-html"],
     list(get_scenario("planar3-reduced").methods)),
])
def test_unknown_names_list_the_valid_ones(argv, valid, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "unknown" in err
    assert err.startswith(f"usage: taskqp {argv[0]}"), "a usage error after parsing prints the usage line too"
    for name in valid:
        assert name in err


@pytest.mark.parametrize("argv", [
    ["compare", "planar5-line", "--duration", "abc"],
    ["compare", "planar5-line", "--duration", "-1"],
    ["compare", "planar5-line", "--duration", "0"],
    ["compare", "planar5-line", "--duration", "nan"],
    ["demo", "planar5-line", "--duration", "abc"],
    ["bench", "--steps", "abc"],
    ["bench", "--steps", "0"],
    ["compare", "--no-such-option"],
    ["no-such-command"],
    ["demo", "planar5-line", "--duration", "1e9"],
    ["compare", "planar5-line", "--duration", "inf"],
    ["scenarios", "extra-argument"],
    ["compile", "--processes", "0"],
    ["compile", "--processes", "two"],
])
def test_malformed_input_gives_usage_and_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "usage:" in err and "error:" in err


def _option_entries(help_text: str) -> dict[str, str]:
    """Each option/positional of an argparse help with its description (empty when undocumented)."""
    entries: dict[str, str] = {}
    current: list[str] = []
    for line in help_text.splitlines():
        entry = re.match(r"^  (\S.*?)(?:\s{2,}(\S.*))?$", line)  # "  --out OUT   output folder" or "  --live"
        if entry:
            current = [w.rstrip(",") for w in entry.group(1).split() if w.startswith("-") or w.islower()]
            for name in current:
                entries[name] = entry.group(2) or ""
        elif current and line.startswith("   ") and line.strip():  # the description continues
            for name in current:
                entries[name] = f"{entries[name]} {line.strip()}".strip()
        else:
            current = []
    return entries


@pytest.mark.parametrize("command", sorted(OPTIONS))
def test_help_documents_every_option(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    entries = _option_entries(text)
    for option in [*OPTIONS[command], "--help"]:
        assert option in text, f"{command} --help does not mention {option}"
        assert entries.get(option), f"{command} --help does not describe {option}"
    assert set(entries) - {"-h", "--help"} == set(OPTIONS[command]), "an option missing from this test's list"


def test_top_level_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for command in OPTIONS:
        assert command in text


def test_scenarios_lists_every_scenario(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name, sc in SCENARIOS.items():
        assert name in out and ", ".join(sc.methods) in out


def test_real_exit_codes_through_python_m(tmp_path):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "taskqp.cli", *args], capture_output=True, text=True, env=env,
                              cwd=tmp_path, timeout=300)

    ok = run("compare", "planar5-line", "--json", "--duration", "0.05", "--methods", "ex")
    assert ok.returncode == 0, ok.stderr
    assert set(_strict_json(ok.stdout)["methods"]) == {"ex"}
    unknown = run("compare", "nowhere", "--json")
    assert unknown.returncode == 2
    assert all(name in unknown.stderr for name in SCENARIOS)
    bad = run("compare", "--duration", "abc")
    assert bad.returncode == 2 and "usage:" in bad.stderr


def test_no_plots_writes_no_png(tmp_path, capsys):
    assert main(["demo", "planar5-line", "--duration", "0.05", "--methods", "ex", "--no-plots",
                 "--out", str(tmp_path)]) == 0
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == ["planar5-line_ex.html"], written


@pytest.mark.parametrize("kind", ["file", "unwritable"])
def test_bad_out_is_refused_before_the_simulation(kind, tmp_path, capsys):
    if kind == "file":
        out = tmp_path / "taken"
        out.write_text("a file, not a folder")
    else:
        out = Path("/proc/taskqp-nope")  # /proc takes no new folders, not even for root
    assert main(["demo", "planar5-line", "--methods", "ex", "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("usage: taskqp demo") and f"--out {out}" in captured.err
    assert "| ex |" not in captured.out, "the simulation ran before the output folder was checked"


def test_demo_runs_in_parallel_give_the_sequential_logs_and_files(tmp_path):
    """``taskqp demo`` shares its runs between its process and a worker: the same q̇ every step and the same
    figures in the same order as the sequential ``run_methods`` + ``write_outputs`` (a run is deterministic)."""
    from taskqp.cli import run_methods, write_outputs
    from taskqp.demo_runs import DemoRuns

    scenario, methods = get_scenario("planar5-line"), ["dls", "ex", "wqp"]
    sequential = run_methods(scenario, methods, 0.05, progress=False)
    files = write_outputs(scenario, sequential, tmp_path / "sequential", html=False)
    with DemoRuns(scenario, tmp_path / "parallel", processes=2) as runs:
        logs = runs.run(methods, 0.05)
        runs.draw_scenario_figures(logs)
        written = runs.written()
    assert list(logs) == methods
    for m in methods:
        assert np.array_equal(logs[m].qdot, sequential[m].qdot) and logs[m].status == sequential[m].status, m
    assert [p.name for p in written] == [p.name for p in files] and all(p.is_file() for p in written)


def test_progress_lines_when_stderr_is_not_a_terminal(capsys):
    assert main(["compare", "planar5-line", "--duration", "0.2", "--methods", "dls", "--json"]) == 0
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.startswith("planar5-line dls: ")]
    assert lines and all("ETA" in line and "steps)" in line for line in lines), captured.err
    assert "100% (201/201 steps)" in lines[-1]
    assert _strict_json(captured.out)["scenario"] == "planar5-line", "progress lines must stay off stdout"


def test_not_applicable_cells_for_conflicting_tasks_and_no_obstacle(capsys):
    assert main(["compare", "planar4-priorities", "--duration", "0.1", "--methods", "p111"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.startswith("| p111 |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "n/a", "planar4-priorities has no obstacle"
    assert cells[6:8] == ["n/a", "n/a"], "its tasks conflict by design: no goal to reach or get stuck before"
    assert "conflict by design" in out


def test_version_through_python_m_taskqp(tmp_path):
    import taskqp

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    run = subprocess.run([sys.executable, "-m", "taskqp", "--version"], capture_output=True, text=True, env=env,
                         cwd=tmp_path, timeout=120)
    assert run.returncode == 0 and run.stdout.strip() == f"taskqp {taskqp.__version__}"
    bad = subprocess.run([sys.executable, "-m", "taskqp", "demo", "--duration", "abc"], capture_output=True,
                         text=True, env=env, cwd=tmp_path, timeout=120)
    assert bad.returncode == 2 and "usage: taskqp demo" in bad.stderr
