"""Helpers for the tests that kill a driver and check that its workers go with it."""

from __future__ import annotations

import os
import subprocess
import time

import psutil

# Generous limits: on a loaded machine the kernel's teardown can take seconds; what the tests check is that it ends.
DRIVER_EXIT_S = 60.0
WORKERS_EXIT_S = 30.0


def kill_driver(proc: subprocess.Popen, workers: list[psutil.Process], sig: int) -> None:
    """Send `sig` to the driver; fail, saying how long each part took and the machine's load, unless the driver and
    then every worker exit within the limits."""
    os.kill(proc.pid, sig)
    start = time.monotonic()
    try:
        proc.wait(DRIVER_EXIT_S)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"the driver outlived signal {sig} by {DRIVER_EXIT_S:.0f} s "
                             f"({psutil.Process(proc.pid).status()}); load {os.getloadavg()}") from None
    driver_s = time.monotonic() - start
    _gone, alive = psutil.wait_procs(workers, timeout=WORKERS_EXIT_S)
    assert alive == [], (f"workers {[(p.pid, p.status()) for p in alive]} outlived their driver (gone after "
                         f"{driver_s:.2f} s) by {WORKERS_EXIT_S:.0f} s; load {os.getloadavg()}")


def end_all(proc: subprocess.Popen, workers: list[psutil.Process]) -> None:
    """Never leave a process behind, even when a test failed (orphans are ended by pid)."""
    for p in workers:
        try:
            p.kill()
        except psutil.Error:
            pass
    if proc.poll() is None:
        proc.kill()
    try:
        proc.wait(DRIVER_EXIT_S)
    except subprocess.TimeoutExpired:
        pass
