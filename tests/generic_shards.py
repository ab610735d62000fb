"""A shard set that is not CALVIN-shaped for the trainer: the committed fixture converted, then its manifest made to
declare another action vector (robot_obs: 15 dims, metres and radians, a ±1 gripper state last) with no bounds.

The frames keep CALVIN's columns (this oe-data's reader accepts no other frames schema yet); only the manifest's
"source" section changes. With `--cameras rgb_gripper` a run sees one camera.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from fixtures import CALVIN_TINY
from oe_data.shards.files import write_json


def convert_fixture(out: Path, subsets: tuple[str, ...] = ("lang", "vdl")) -> Path:
    """The fixture's training split converted with every window of `subsets`; returns the shard set."""
    from oe_data.config import ConvertConfig
    from oe_data.convert import convert

    convert(CALVIN_TINY / "training", out, ConvertConfig(subsets=subsets, fractions={s: 1.0 for s in subsets}))
    return out


def declare_action(shards: Path, out: Path, action: str = "robot_obs") -> Path:
    """A copy of `shards` whose manifest names `action` as the vector a policy outputs, with action_bounds null."""
    shutil.copytree(shards, out)
    path = out / "manifest.json"
    manifest = json.loads(path.read_text())
    source = manifest["source"]
    assert action in [v["name"] for v in source["vectors"]], action
    source.update(action=action, action_bounds=None, state=None)
    write_json(path, manifest)
    return out
