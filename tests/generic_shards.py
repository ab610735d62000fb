"""A shard set that is not CALVIN-shaped for the trainer: the committed fixture converted, then its manifest made to
declare another action vector (robot_obs: 15 dims, metres and radians, a ±1 gripper state last) with no bounds.

The frames keep CALVIN's columns (this oe-data's reader accepts no other frames schema yet); the manifest's
"source" says what the contract of shard-set format 3 says, filled in from the frames table where the
conversion did not write it. With `--cameras rgb_gripper` a run sees one camera.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.ipc

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "calvin_tiny"
FRAME_COLUMNS = ("frame_index", "episode", "scene")


def convert_fixture(out: Path, subsets: tuple[str, ...] = ("lang", "vdl")) -> Path:
    """The fixture's training split converted with every window of `subsets`; returns the shard set."""
    from oe_data.config import ConvertConfig
    from oe_data.convert import convert

    convert(FIXTURE / "training", out, ConvertConfig(subsets=subsets, fractions={s: 1.0 for s in subsets}))
    return out


def frames_schema(shards: Path) -> pa.Schema:
    manifest = json.loads((shards / "manifest.json").read_text())
    path = shards / manifest["shards"]["frames"][0]["path"]
    with pa.memory_map(str(path)) as source:
        return pa.ipc.open_file(source).schema


def declare_action(shards: Path, out: Path, action: str = "robot_obs") -> Path:
    """A copy of `shards` whose manifest names `action` as the vector a policy outputs, with action_bounds null."""
    shutil.copytree(shards, out)
    path = out / "manifest.json"
    manifest = json.loads(path.read_text())
    source = manifest["source"]
    schema = frames_schema(out)
    vectors = [f for f in schema if pa.types.is_fixed_size_list(f.type)]
    cameras = [f for f in schema if pa.types.is_binary(f.type) and f.name not in FRAME_COLUMNS]
    source.setdefault("vectors", [{"name": f.name, "dim": f.type.list_size, "names": None} for f in vectors])
    source.setdefault("cameras", [{"name": f.name, "shape": None, "storage": "array"} for f in cameras])
    assert action in [v["name"] for v in source["vectors"]], action
    source.update(action=action, action_bounds=None, state=None)
    path.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return out
