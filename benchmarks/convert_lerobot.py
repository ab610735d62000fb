"""Converting a LeRobot video dataset against its floor, and peak RSS against the dataset's length.

    .venv/bin/python benchmarks/convert_lerobot.py [--episodes 12] [--length 65] [--size 128] [--repeat 3]

The dataset comes from fixtures/generate_lerobot.py (v3.0, AV1 with LeRobot's encoder defaults, two cameras:
size x size and 3/4 size x size). The conversion builds lang, vdl and vgr over every window (fraction 1, so
every frame is needed; 32-frame VGR segments), one process, Arrow. The floor is the unavoidable work, run in
this process with passes interleaved, best pass kept: PyAV decoding every frame of the dataset's mp4 files once
(rgb24 arrays) and JPEG-encoding each decoded picture once (oe_data.images, the conversion's codec).
Peak RSS: a fresh process converts a dataset of E and of 4E episodes (VmHWM).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import av  # noqa: E402
from av.video.reformatter import VideoReformatter  # noqa: E402

from benchmarks.lerobot_decode import fixture  # noqa: E402
from fixtures.generate_lerobot import generate  # noqa: E402
from oe_data import images  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.convert import convert  # noqa: E402
from oe_data.config import SUBSETS  # noqa: E402

CONFIG = ConvertConfig(subsets=("lang", "vdl", "vgr"), fractions={s: 1.0 for s in SUBSETS}, segment_length=32)


def convert_seconds(root: Path, out: Path) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    convert(root, out, CONFIG)
    return time.perf_counter() - t


def floor_seconds(root: Path) -> float:
    t = time.perf_counter()
    for path in sorted((root / "videos").rglob("*.mp4")):
        reformatter = VideoReformatter()
        with av.open(str(path)) as container:
            for frame in container.decode(container.streams.video[0]):
                images.encode(reformatter.reformat(frame, format="rgb24").to_ndarray())
    return time.perf_counter() - t


def peak_rss_mb(root: Path, out: Path) -> float:
    """Peak RSS (VmHWM, MB) of a fresh process converting `root`."""
    code = (
        "import re, sys; sys.path.insert(0, %r)\n"
        "from benchmarks.convert_lerobot import CONFIG, convert\n"
        "convert(%r, %r, CONFIG)\n"
        "print(int(re.search(r'VmHWM:\\s+(\\d+)', open('/proc/self/status').read()).group(1)))"
    ) % (str(ROOT), str(root), str(out))
    shutil.rmtree(out, ignore_errors=True)
    run = subprocess.run([sys.executable, "-W", "ignore", "-c", code], check=True, capture_output=True, text=True)
    return int(run.stdout.split()[-1]) / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--length", type=int, default=65, help="frames per episode")
    ap.add_argument("--size", type=int, default=128, help="camera width in pixels")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repetitions; the best of each is kept")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="oe-lerobot-convert-"))
    try:
        video = generate(tmp / "video", fixture("v3-video", args.episodes, args.length, args.size))
        frames = args.episodes * args.length
        best = {"convert": float("inf"), "floor": float("inf")}
        for _ in range(args.repeat):  # interleaved, so that machine noise hits both alike
            best["convert"] = min(best["convert"], convert_seconds(video, tmp / "out"))
            best["floor"] = min(best["floor"], floor_seconds(video))
        long = generate(tmp / "long", fixture("v3-video", args.episodes * 4, args.length, args.size))
        rss = {"x1": peak_rss_mb(video, tmp / "rss1"), "x4": peak_rss_mb(long, tmp / "rss4")}
        print(json.dumps({
            "frames": frames,
            "cameras": [[args.size, args.size], [args.size * 3 // 4, args.size]],
            "convert_fps": round(frames / best["convert"], 1),
            "floor_fps": round(frames / best["floor"], 1),
            "ratio_convert_vs_floor": round(best["floor"] / best["convert"], 3),
            "peak_rss_mb": {k: round(v, 1) for k, v in rss.items()},
            "peak_rss_ratio_x4_vs_x1": round(rss["x4"] / rss["x1"], 3),
        }, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
