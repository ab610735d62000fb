"""Killing the driver of `oe-bench eval --workers N` (SIGTERM or SIGKILL) takes its env workers with it."""

from __future__ import annotations

import select
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest

from tests.processes import end_all, kill_driver

ROOT = Path(__file__).resolve().parents[1]
DRIVER = """
import sys
sys.path.insert(0, {root!r})
import numpy as np
from oe_bench.evaluate.rollout import RolloutConfig, SequenceSpec, SubtaskSpec
from oe_bench.evaluate.runner import RunOptions, run_evaluation
from oe_bench.evaluate.standin import ForwardPolicyFactory, StandInEnvSpec

# Chains that never end (an impossible task, a huge budget): the driver is killed while both workers roll out.
# Each step sleeps (wait_ms) rather than spins, so that two endless rollouts do not take the machine's cores from
# the test and the dying driver.
seqs = [SequenceSpec(i, "lang", np.zeros(15), np.zeros(24), (SubtaskSpec("X", ("x",)),)) for i in range(4)]

def progress(event, data):
    if event == "estimate":
        print("running", flush=True)

if __name__ == "__main__":  # spawned workers import this file
    run_evaluation(seqs, ["lang"], StandInEnvSpec(impossible=("X",), wait_ms=5), ForwardPolicyFactory(), {out!r},
                   RolloutConfig(max_steps=10 ** 9), RunOptions(workers=2, serve_policy=False, calibrate_steps=2),
                   progress=progress)
"""


def first_line(proc: subprocess.Popen, timeout_s: float = 120.0) -> str:
    """The driver's first line, or "" after `timeout_s`: a stalled driver fails the test instead of hanging the run."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline().strip() if ready else ""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_pool_workers_die_with_their_driver(tmp_path, sig):
    script = tmp_path / "driver.py"
    script.write_text(DRIVER.format(root=str(ROOT), out=str(tmp_path / "out")))
    driver = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                              text=True, cwd=tmp_path)
    workers: list[psutil.Process] = []
    try:
        assert first_line(driver) == "running"  # both workers built and rolling out
        workers = psutil.Process(driver.pid).children()
        assert len(workers) >= 2  # the two env workers (and the resource tracker)
        kill_driver(driver, workers, sig)
    finally:
        end_all(driver, workers)
