"""oe_data.executors: the process pool and Ray give the bytes of a serial run; resume works across executors."""

from __future__ import annotations

import pytest

from oe_data.config import ConvertConfig
from oe_data.convert import RunOptions, convert_split
from oe_data.errors import ConfigError
from oe_data.executors import make_executor
from oe_data.sources.calvin import CalvinSplit
from tests.test_convert import tree_bytes

CONFIG = ConvertConfig(subsets=("lang", "vos", "vdl", "vgr"), shard_size=60)  # vos: the bank is a Ray task too


class Crash(Exception):
    pass


def test_resume_across_executors_and_ray_matches_local(calvin_root, tmp_path):
    pytest.importorskip("ray")
    split = CalvinSplit(calvin_root / "validation")
    convert_split(split, tmp_path / "local", CONFIG)

    seen = []

    def crash_mid_way(event, name, advance, total):
        if event == "frames" and advance:
            seen.append(advance)
            if len(seen) == 3:  # crash after three of the six jobs have finished
                raise Crash

    with pytest.raises(Crash):
        convert_split(split, tmp_path / "resumed", CONFIG, progress=crash_mid_way)
    assert not (tmp_path / "resumed" / "manifest.json").exists()
    convert_split(split, tmp_path / "resumed", CONFIG, RunOptions(workers=2, executor="ray", resume=True))
    assert tree_bytes(tmp_path / "resumed") == tree_bytes(tmp_path / "local")

    convert_split(split, tmp_path / "ray", CONFIG, RunOptions(workers=2, executor="ray"))
    assert tree_bytes(tmp_path / "ray") == tree_bytes(tmp_path / "local")


def test_executor_options_are_checked():
    with pytest.raises(ConfigError, match="unknown executor 'dask'"):
        with make_executor("dask"):
            pass
    with pytest.raises(ConfigError, match="--workers must be at least 1"):
        with make_executor("local", 0):
            pass
