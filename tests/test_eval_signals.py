"""Killing the driver of `oe-bench eval --workers N` (SIGTERM or SIGKILL) takes its env workers with it."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DRIVER = """
import sys
sys.path.insert(0, {root!r})
import numpy as np
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, SubtaskSpec
from oe_bench.evaluate.runner import RunOptions, run_evaluation
from oe_bench.evaluate.standin import ForwardPolicyFactory, StandInEnvSpec

# Chains that never end (an impossible task, a huge budget): the driver is killed while both workers roll out.
seqs = [SequenceSpec(i, "lang", np.zeros(15), np.zeros(24), (SubtaskSpec("X", ("x",)),)) for i in range(4)]

def progress(event, data):
    if event == "estimate":
        print("running", flush=True)

if __name__ == "__main__":  # spawned workers import this file
    run_evaluation(seqs, ["lang"], StandInEnvSpec(impossible=("X",)), ForwardPolicyFactory(), {out!r},
                   RolloutConfig(max_steps=10 ** 9), RunOptions(workers=2, serve_policy=False, calibrate_steps=2),
                   progress=progress)
"""


def first_line(proc: subprocess.Popen, timeout_s: float = 120.0) -> str:
    """The driver's first line, or "" after `timeout_s`: a stalled driver fails the test instead of hanging the run."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline().strip() if ready else ""


def children(pid: int) -> set[int]:
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(stat.parent.name))
    return found


def alive(pid: int) -> bool:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return False
    return fields[0] != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_pool_workers_die_with_their_driver(tmp_path, sig):
    script = tmp_path / "driver.py"
    script.write_text(DRIVER.format(root=str(ROOT), out=str(tmp_path / "out")))
    driver = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True, cwd=tmp_path)
    workers: set[int] = set()
    try:
        assert first_line(driver) == "running"  # both workers built and rolling out
        workers = children(driver.pid)
        assert len(workers) >= 2  # the two env workers (and the resource tracker)
        os.kill(driver.pid, sig)
        driver.wait(10)
        deadline = time.monotonic() + 10
        while any(alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [w for w in workers if alive(w)]
    finally:
        for pid in [driver.pid, *workers, *children(driver.pid)]:  # never leave a process behind, even on failure
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
