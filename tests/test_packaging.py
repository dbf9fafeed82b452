"""Packaging: the wheel ships the robots, a non-editable install loads every robot from outside the repo."""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_install_loads_every_bundled_robot(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels)], check=True, cwd=tmp_path)
    wheel = next(wheels.glob("taskqp-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    licences = [n for n in names if n.endswith(".dist-info/licenses/LICENSE")]
    assert licences, f"the wheel carries no LICENSE: {names}"
    assert "BSD 3-Clause" in zipfile.ZipFile(wheel).read(licences[0]).decode()
    assert "taskqp/py.typed" in names, "the wheel does not mark the package as typed"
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


def test_every_package_folder_is_listed_in_pyproject():
    """robots/ ships as taskqp.robots (package-dir), which setuptools' discovery cannot express: the list is
    explicit, and this test keeps it complete (a new subpackage missing from it would be left out of the wheel)."""
    import re

    text = (ROOT / "pyproject.toml").read_text()
    listed = set(re.findall(r'"(taskqp(?:\.\w+)*)"', text.split("packages = [", 1)[1].split("]", 1)[0]))
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "taskqp").rglob("__init__.py")}
    assert found | {"taskqp.robots"} == listed
