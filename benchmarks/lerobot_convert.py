"""Converting LeRobot video datasets of several lengths against their floor, peak RSS per length, shard reads.

    .venv/bin/python benchmarks/lerobot_convert.py [--episodes 6,12,24,48] [--length 65] [--size 128] [--repeat 3]

Each dataset comes from fixtures/generate_lerobot.py (v3.0, AV1 with LeRobot's encoder defaults, two cameras:
size x size and 3/4 size x size, 65-frame episodes). The conversion builds lang, vdl and vgr over every window
(fraction 1, so every frame is needed; 32-frame VGR segments), one process, Arrow. The floor is the unavoidable
work, run in this process with passes interleaved, best pass kept: PyAV decoding every frame of the dataset's mp4
files once (rgb24 arrays) and JPEG-encoding each decoded picture once (oe_data.images, the conversion's codec).
Peak RSS: a fresh process per length converts that dataset (VmHWM: ru_maxrss carries the parent's peak over fork).
Shard read: every frame of the converted set read back with oe_data's ShardSet.frame (both cameras decoded), the
read a trainer does instead of decoding video.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.fresh import run_fresh  # noqa: E402
from benchmarks.lerobot_decode import add_dataset_options, fixture, video_floor_seconds  # noqa: E402
from benchmarks.timing import least_each  # noqa: E402
from fixtures.generate_lerobot import generate  # noqa: E402
from oe_data.config import SUBSETS, ConvertConfig  # noqa: E402
from oe_data.convert import convert  # noqa: E402
from oe_data.shards.reader import ShardSet  # noqa: E402

CONFIG = ConvertConfig(subsets=("lang", "vdl", "vgr"), fractions={s: 1.0 for s in SUBSETS}, segment_length=32)


def convert_seconds(root: Path, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    convert(root, out, CONFIG)
    return time.perf_counter() - t


def read_seconds(out: Path) -> float:
    ds = ShardSet(out)
    t = time.perf_counter()
    for f in ds.frame_indices:
        ds.frame(int(f))
    return time.perf_counter() - t


def peak_rss_mb(root: Path, out: Path) -> float:
    """Peak RSS (VmHWM, MB) of a fresh process converting `root`."""
    body = "from benchmarks.lerobot_convert import CONFIG, convert\nconvert(%r, %r, CONFIG)\nprint(hwm())" % (
        str(root), str(out))
    shutil.rmtree(out, ignore_errors=True)
    return int(run_fresh(body)[-1]) / 1024


def measure(root: Path, tmp: Path, frames: int, repeat: int) -> dict:
    """Best-of-`repeat` conversion, floor and shard read of one dataset, and its conversion's peak RSS."""
    best = least_each({"convert": lambda: convert_seconds(root, tmp / "out"),  # read reads what convert wrote
                       "floor": lambda: video_floor_seconds(root, encode=True),
                       "read": lambda: read_seconds(tmp / "out")}, repeat)
    return {"frames": frames, "convert_fps": round(frames / best["convert"], 1),
            "floor_fps": round(frames / best["floor"], 1),
            "ratio_convert_vs_floor": round(best["floor"] / best["convert"], 3),
            "shard_read_fps": round(frames / best["read"], 1),
            "peak_rss_mb": round(peak_rss_mb(root, tmp / "rss"), 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_dataset_options(ap, "6,12,24,48", "dataset lengths in episodes, comma-separated")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="oe-lerobot-convert-"))
    try:
        rows = []
        for episodes in (int(e) for e in args.episodes.split(",")):
            root = generate(tmp / f"video-{episodes}", fixture("v3-video", episodes, args.length, args.size))
            rows.append(measure(root, tmp, episodes * args.length, args.repeat))
            shutil.rmtree(root)
        print(json.dumps({
            "cameras": [[args.size, args.size], [args.size * 3 // 4, args.size]],
            "sizes": rows,
            "peak_rss_ratio_longest_vs_shortest": round(rows[-1]["peak_rss_mb"] / rows[0]["peak_rss_mb"], 3),
        }, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
