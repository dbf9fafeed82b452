"""`taskqp demo --live`: prints the meshcat URL (127.0.0.1), and SIGTERM leaves no server and no port behind."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _port_open(port: int) -> bool:
    with socket.socket() as sock:
        sock.settimeout(0.5)
        return sock.connect_ex(("127.0.0.1", port)) == 0


def _children(pid: int) -> list[int]:
    """Processes whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()
    except OSError:
        return False


def test_sigterm_stops_the_live_demo_and_its_server(tmp_path):
    command = [sys.executable, "-m", "taskqp.cli", "demo", "planar5-line", "--live", "--methods", "ex",
               "--duration", "0.3", "--no-plots", "--no-html", "--out", str(tmp_path)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    url, lines = None, []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and url is None:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        match = re.search(r"meshcat: (http://127\.0\.0\.1:(\d+)/\S*)", line)
        if match:
            url, port = match.group(1), int(match.group(2))
    assert url is not None, "no meshcat URL printed:\n" + "".join(lines)
    assert _port_open(port), "the live server answers on 127.0.0.1"
    server_pids = _children(proc.pid)
    assert server_pids, "the demo started its meshcat server as a child process"
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=20)
    time.sleep(0.5)
    assert not _port_open(port), "the web port is free after SIGTERM"
    alive = [p for p in server_pids if _alive(p)]
    assert not alive, f"orphaned meshcat server processes: {alive}"
