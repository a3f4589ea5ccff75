"""What the terminal shows of a run: the per-sequence table and the live progress line."""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping
from typing import Any, TextIO

#: (summary key, column header) of the per-sequence table, in the order shown.
SEQUENCE_COLUMNS = (
    ("focus_near_rmse_m", "near m"),
    ("focus_far_rmse_m", "far m"),
    ("image_rmse_px", "img px"),
    ("distance_rmse_m", "dist m"),
    ("rotation_error_final", "rot fin"),
    ("solve_p99_ms", "p99 ms"),
    ("solve_failures", "fails"),
)

_PROGRESS = re.compile(r"^\[cinepilot\s+[-\d.]+\] progress: (.*)$")


def cell(value: Any) -> str:
    """A table cell: ``-`` for an inactive term, 3 significant digits for a float."""
    if value is None:
        return "-"
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def sequence_table(sequences: Mapping[str, Mapping[str, Any]]) -> str:
    """One row per sequence of ``summary.json``'s ``sequences`` (metrics over its 2nd half)."""
    width = max([len("sequence")] + [len(name) for name in sequences])
    lines = [f"{'sequence':{width}s} " + " ".join(f"{h:>8s}" for _, h in SEQUENCE_COLUMNS)]
    for name, metrics in sequences.items():
        lines.append(
            f"{name:{width}s} "
            + " ".join(f"{cell(metrics.get(k)):>8s}" for k, _ in SEQUENCE_COLUMNS)
        )
    if not sequences:
        lines.append("(no sequence was flown to its end)")
    return "\n".join(lines)


class ProgressEcho:
    """Echo the daemon's event lines; its ``progress`` events as one updating line on a TTY.

    On a terminal the progress line is rewritten in place (``\\r``) and any other event
    starts on a fresh line below it; into a file or a pipe every line is printed as is.
    """

    def __init__(self, stream: TextIO | None = None, tty: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stdout
        self.tty = self.stream.isatty() if tty is None else tty
        self._open = 0  # length of the progress line on screen, 0: none

    def line(self, text: str) -> None:
        m = _PROGRESS.match(text)
        if m is not None and self.tty:
            shown = "  flying: " + m.group(1)
            pad = max(0, self._open - len(shown))
            self.stream.write("\r" + shown + " " * pad)
            self._open = len(shown)
        else:
            self.close()
            self.stream.write("  " + text + "\n")
        self.stream.flush()

    def close(self) -> None:
        """End the progress line (before anything else is printed)."""
        if self._open:
            self.stream.write("\n")
            self._open = 0
            self.stream.flush()
