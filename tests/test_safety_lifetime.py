"""Pool workers die with their driver (SIGKILL and SIGTERM of the driver)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest

from tests.processes import end_all, kill_driver

ROOT = Path(__file__).resolve().parents[1]

# A driver that runs long jobs on convert's local process pool (the pool `convert --workers 2` uses).
DRIVER = textwrap.dedent("""
    import time
    from oe_data.executors import make_executor
    with make_executor("local", 2) as executor:
        for _ in executor.map_unordered(time.sleep, [120.0] * 4):
            pass
""")


def _workers(driver: psutil.Process, n: int, timeout: float = 60.0, settle: float = 1.0) -> list[psutil.Process]:
    """The driver's pool workers once `n` of them run the job (spawned children other than the resource tracker)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kids = [p for p in driver.children() if "resource_tracker" not in " ".join(p.cmdline())]
        if len(kids) >= n:
            time.sleep(settle)  # let their initializers run
            return kids
        time.sleep(0.2)
    raise AssertionError("the pool workers did not start")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_workers_die_with_their_driver(sig):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", DRIVER], cwd=ROOT, env=env)
    workers: list[psutil.Process] = []
    try:
        workers = _workers(psutil.Process(proc.pid), 2)
        kill_driver(proc, workers, sig)
    finally:
        end_all(proc, workers)


def test_die_with_parent_in_a_plain_child():
    """The mechanism alone: a grandchild that called die_with_parent exits when its parent is killed."""
    code = textwrap.dedent("""
        import os, subprocess, sys, time
        child = subprocess.Popen([sys.executable, "-c",
            "import os, time; from oe_data.lifetime import die_with_parent; die_with_parent(%d); time.sleep(120)"
            % os.getpid()])
        print(child.pid, flush=True)
        time.sleep(120)
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
    try:
        child = psutil.Process(int(proc.stdout.readline()))
        time.sleep(1.5)  # let it import and arm
        kill_driver(proc, [child], signal.SIGKILL)
    finally:
        end_all(proc, [child])


def test_killed_convert_leaves_no_workers(calvin_root, tmp_path):
    """The command itself: SIGKILL `oe-data convert --workers 2` mid-run; its workers go within seconds."""
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = ["convert", str(calvin_root / "training"), "--out", str(out), "--subsets", "lang,vdl", "--shard-size", "15",
            "--workers", "2"]
    proc = subprocess.Popen([sys.executable, "-c", "from cli.data import main; main()", *args], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[psutil.Process] = []
    try:
        # Killed as soon as its workers exist (the whole conversion takes ~2 s): a worker whose initializer has not
        # run yet still sees that its driver (whose pid it was given) is gone, and exits.
        workers = _workers(psutil.Process(proc.pid), 2, settle=0.0)
        kill_driver(proc, workers, signal.SIGKILL)
        assert not (out / "manifest.json").exists(), "the conversion finished before it could be killed"
    finally:
        end_all(proc, workers)
