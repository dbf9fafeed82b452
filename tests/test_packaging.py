"""Packaging: the wheel holds every package folder found by discovery and the robots; a non-editable install
loads every robot from outside the repo."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from this checkout (no dependencies, no isolation: the build tools of this venv)."""
    wheels = tmp_path_factory.mktemp("wheels")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels)], check=True, cwd=wheels)
    return next(wheels.glob("taskqp-*.whl"))


def test_wheel_holds_every_package_folder_the_robots_and_the_licence(wheel):
    """The build backend (flit, ``[tool.flit.module]``) leaves no folder of taskqp/ out and takes nothing
    from outside it; the bundled URDFs, py.typed and the LICENSE ride along."""
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = {p.relative_to(ROOT).as_posix() for p in (ROOT / "taskqp").rglob("__init__.py")}
    assert "taskqp/robots/__init__.py" in packages
    assert packages <= names, f"package folders missing from the wheel: {sorted(packages - names)}"
    urdfs = {p.relative_to(ROOT).as_posix() for p in (ROOT / "taskqp" / "robots").glob("*.urdf")}
    assert len(urdfs) == 5 and urdfs <= names, f"bundled URDFs missing from the wheel: {sorted(urdfs - names)}"
    outside = {n for n in names if not n.startswith(("taskqp/", "taskqp-"))}
    assert not outside, f"the wheel ships files from outside the package: {sorted(outside)}"
    licences = [n for n in names if n.endswith(".dist-info/licenses/LICENSE")]
    assert licences, f"the wheel carries no LICENSE: {sorted(names)}"
    assert "BSD 3-Clause" in zipfile.ZipFile(wheel).read(licences[0]).decode()
    assert "taskqp/py.typed" in names, "the wheel does not mark the package as typed"


def test_wheel_install_loads_every_bundled_robot(wheel, tmp_path):
    scratch = tmp_path / "venv"
    venv.create(scratch, with_pip=False)
    python = scratch / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    # the scratch venv sees the dependencies installed here (their own .pth files included); its own
    # site-packages comes first, so `import taskqp` finds the wheel, not this checkout
    deps = sysconfig.get_paths()["purelib"]
    (Path(site) / "zz_deps.pth").write_text(f"import site; site.addsitedir({deps!r})\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True, cwd=tmp_path)
    code = ("import taskqp, sys; names = ['planar3', 'planar4', 'planar5', 'lwr', 'dual_lwr'];"
            "robots = [taskqp.load_robot(n) for n in names]; print(taskqp.__file__);"
            "print([r.nq for r in robots])")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(python), "-c", code], check=True, capture_output=True, text=True, cwd=tmp_path,
                         env=env).stdout
    location, sizes = out.strip().splitlines()
    assert location.startswith(site), f"taskqp imported from {location}, not from the wheel install"
    assert sizes == "[3, 4, 5, 7, 14]"

