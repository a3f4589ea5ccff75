"""``cinepilot sim --console HOST:PORT``: the console beside the simulated system.

The whole simulator (mock vehicle, world and daemon processes on loopback) with the
console as one more process; the URL it prints serves the daemon's live status.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from cinepilot.adapters.zenoh_session import free_tcp_port

pytestmark = pytest.mark.timeout(300)


def test_sim_serves_the_console_at_the_printed_url(tmp_path: Path) -> None:
    port = free_tcp_port()
    cmd = [sys.executable, "-m", "cinepilot", "sim", "--console", f"127.0.0.1:{port}",
           "--duration", "4", "--no-frames", "--out", str(tmp_path / "run")]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    try:
        url = None
        for line in proc.stdout:
            found = re.search(r"console at (http://\S+)", line)
            if found:
                url = found.group(1)
                break
        assert url == f"http://127.0.0.1:{port}/"
        states: set[str] = set()
        deadline = time.monotonic() + 120.0
        # Until the daemon, through the console, says it flies the shot.
        while "engaged" not in states:
            assert time.monotonic() < deadline, f"no engaged status at {url}: {states}"
            try:
                with urllib.request.urlopen(url + "api/status", timeout=5) as r:
                    states.add(json.load(r)["state"])
            except urllib.error.HTTPError as exc:
                assert exc.code == 503  # no status yet
            except urllib.error.URLError:
                pass  # the console process is still starting
            time.sleep(0.2)
        with urllib.request.urlopen(url, timeout=5) as r:
            assert "cinepilot console" in r.read().decode()
        rest = proc.stdout.read()
        assert proc.wait(timeout=180) == 0, rest
        assert "summary.json" in rest
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert (tmp_path / "run" / "console.log").exists()
