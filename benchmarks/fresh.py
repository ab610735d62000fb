"""What several benchmarks share: code run by a fresh interpreter, with its peak RSS read from the kernel."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# VmHWM, not ru_maxrss: on Linux ru_maxrss carries the parent's peak over fork and exec.
_PRELUDE = ("import re, sys; sys.path.insert(0, %r)\n"
            "hwm = lambda: int(re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1))\n")


def run_fresh(body: str) -> list[str]:
    """The words `body` prints, run by a fresh interpreter with the repository on its path; in `body`, `hwm()` is
    the process's peak RSS so far (kB)."""
    code = _PRELUDE % str(ROOT) + body
    return subprocess.run([sys.executable, "-W", "ignore", "-c", code], check=True, capture_output=True,
                          text=True).stdout.split()
