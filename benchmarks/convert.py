"""Convert throughput against the floor measured in the same run, peak RSS at 1x and 4x, shard size.
(Worker scaling and Ray: benchmarks/scale.py.)

    .venv/bin/python benchmarks/convert.py [--src SPLIT] [--scale 1] [--repeat 3]

The floor is the unavoidable work: load each needed frame's arrays once and encode its two images
once. Ratios, not absolute times, are what to compare across machines.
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
from oe_data import images  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.convert import RunOptions, convert_split  # noqa: E402
from oe_data.plan import make_plan  # noqa: E402
from oe_data.sources.calvin import CalvinSplit  # noqa: E402

CONFIG = ConvertConfig(subsets=("lang", "vdl", "vgr"), shard_size=500)


def floor_fps(split: CalvinSplit, frames) -> float:
    t = time.perf_counter()
    for f in frames:
        arrays = split.read(int(f))
        images.encode(arrays["rgb_static"])
        images.encode(arrays["rgb_gripper"])
    return len(frames) / (time.perf_counter() - t)


def convert_fps(split: CalvinSplit, n_frames: int, workers: int, tmp: Path) -> float:
    out = tmp / f"out-{workers}"
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    convert_split(split, out, CONFIG, RunOptions(workers=workers))
    return n_frames / (time.perf_counter() - t)


def peak_rss_mb(src: Path, tmp: Path) -> float:
    """Peak RSS (VmHWM, MB) of a whole conversion run in a fresh process."""
    out = tmp / "rss-out"
    shutil.rmtree(out, ignore_errors=True)
    body = ("from benchmarks.convert import CONFIG, CalvinSplit, convert_split\n"
            "convert_split(CalvinSplit(%r), __import__('pathlib').Path(%r), CONFIG)\n"
            "print(hwm())") % (str(src), str(out))
    return int(run_fresh(body)[-1]) / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--src", type=Path, help="a CALVIN split folder (default: generate the fixture)")
    ap.add_argument("--scale", type=int, default=2, help="fixture scale for the throughput runs")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repetitions; the best of each is kept")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="oe-bench-"))
    try:
        if args.src:
            srcs = {1: args.src}
        else:
            from fixtures.generate_calvin import generate

            srcs = {s: generate(tmp / f"fixture-x{s}", seed=0, scale=s) / "training" for s in sorted({1, 4, args.scale})}
        src = srcs.get(args.scale, srcs[1])
        split = CalvinSplit(src)
        frames = make_plan(split, CONFIG).frames
        best = {"floor": 0.0, "w1": 0.0}
        for _ in range(args.repeat):  # interleave, so that machine noise hits every variant alike
            best["floor"] = max(best["floor"], floor_fps(split, frames))
            best["w1"] = max(best["w1"], convert_fps(split, len(frames), 1, tmp))
        shard_bytes = sum(p.stat().st_size for p in (tmp / "out-1").rglob("*.arrow"))
        npz_bytes = sum(split.frame_path(int(f)).stat().st_size for f in frames)
        result = {
            "frames": int(len(frames)),
            "floor_fps": round(best["floor"], 1),
            "convert_1_worker_fps": round(best["w1"], 1),
            "ratio_1_worker_vs_floor": round(best["w1"] / best["floor"], 3),
            "shard_bytes_vs_npz_bytes": round(shard_bytes / npz_bytes, 3),
        }
        if len(srcs) > 1:
            rss = {s: peak_rss_mb(p, tmp) for s, p in srcs.items() if s in (1, 4)}
            result["peak_rss_mb"] = {f"x{s}": round(v, 1) for s, v in rss.items()}
            result["peak_rss_ratio_x4_vs_x1"] = round(rss[4] / rss[1], 3)
        print(json.dumps(result, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
