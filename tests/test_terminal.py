"""What `cinepilot sim` shows: the per-sequence table and the one-line progress."""

from __future__ import annotations

import io

from cinepilot.tools.terminal import ProgressEcho, sequence_table

PROGRESS = "[cinepilot   18.05] progress: t=0.7 s seq=seq2_high_angle state=engaged solve=10 ms"


def test_progress_is_one_updating_line_on_a_terminal():
    out = io.StringIO()
    echo = ProgressEcho(out, tty=True)
    echo.line(PROGRESS)
    echo.line(PROGRESS.replace("t=0.7", "t=12.7"))
    echo.line("[cinepilot   19.00] engagement: engaged -> holding: targets stale")
    echo.close()
    text = out.getvalue()
    # Two progress lines rewritten in place, then the event on a line of its own below.
    assert text.count("\r") == 2
    first, second = text.split("\n")[:2]
    assert first.rsplit("\r", 1)[-1].startswith("  flying: t=12.7 s seq=seq2_high_angle")
    assert second == "  [cinepilot   19.00] engagement: engaged -> holding: targets stale"


def test_progress_is_plain_lines_into_a_file():
    out = io.StringIO()
    echo = ProgressEcho(out, tty=False)
    echo.line(PROGRESS)
    echo.line(PROGRESS)
    echo.close()
    assert out.getvalue() == f"  {PROGRESS}\n  {PROGRESS}\n"


def test_sequence_table_has_a_row_per_sequence_and_dashes_for_inactive_terms():
    table = sequence_table({
        "seq2_high_angle": {"focus_near_rmse_m": 0.0837, "focus_far_rmse_m": None,
                            "image_rmse_px": 79.5, "distance_rmse_m": 24.4,
                            "rotation_error_final": 0.0684, "solve_p99_ms": 38.3,
                            "solve_failures": 0},
        "seq5_cowboy": {"image_rmse_px": 12.0},
    })  # fmt: skip
    lines = table.splitlines()
    assert lines[0].split() == ["sequence", "near", "m", "far", "m", "img", "px", "dist", "m",
                                "rot", "fin", "p99", "ms", "fails"]  # fmt: skip
    assert lines[1].split() == ["seq2_high_angle", "0.0837", "-", "79.5", "24.4", "0.0684",
                                "38.3", "0"]  # fmt: skip
    assert lines[2].split() == ["seq5_cowboy", "-", "-", "12", "-", "-", "-", "-"]
    assert "no sequence" in sequence_table({})


def test_sim_shows_why_the_daemon_exited(tmp_path, capsys):
    """A daemon that stops at start-up (a link or Zenoh that would not open) says why."""
    import subprocess
    import sys

    from cinepilot.tools.sim import _follow

    log = tmp_path / "daemon.log"
    script = (
        "import sys\n"
        "print('[cinepilot    1.47] solver: ready in 0.3 s', flush=True)\n"
        "print('cinepilot run: zenoh: cannot listen on tcp/127.0.0.1:40001', flush=True)\n"
        "print('Traceback (most recent call last):', flush=True)\n"
        "print('OSError: [Errno 98] Address already in use', flush=True)\n"
        "sys.exit(1)\n"
    )
    with open(log, "wb") as f:
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=f, stderr=subprocess.STDOUT)
        _follow(log, proc, 60.0, [])
    shown = capsys.readouterr().out
    assert "  [cinepilot    1.47] solver: ready in 0.3 s\n" in shown
    assert "cinepilot run: zenoh: cannot listen on tcp/127.0.0.1:40001" in shown
    assert "daemon exited with code 1" in shown
    assert "OSError: [Errno 98] Address already in use" in shown
