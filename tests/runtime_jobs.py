"""Jobs for tests/test_runtime.py, in a module of their own so that pool and Ray workers import them by name."""

from __future__ import annotations

import os

from oe_data.errors import ConfigError


def square(x: int) -> int:
    return x * x


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ConfigError("three is not allowed", "items.txt", 3)
    return x


class Counter:
    """A worker state that records which process built it."""

    def __init__(self, offset: int):
        self.offset, self.pid = offset, os.getpid()


def make_counter(offset: int = 100) -> Counter:
    return Counter(offset)


def with_state(state: Counter, x: int) -> tuple[int, int, int]:
    return state.offset + x, state.pid, id(state)
