"""Reporting shared by long runs (sweep, co-optimization): durations and log lines beside a bar."""

from __future__ import annotations

import sys


def format_duration(seconds: float) -> str:
    """Seconds as "12.3 s", "4.5 min", "6.7 h" or "8.9 days"."""
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    if seconds < 3 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def default_log(message: str) -> None:
    """Writes one line to stderr without breaking a tqdm progress bar."""
    from tqdm import tqdm

    tqdm.write(message, file=sys.stderr)
