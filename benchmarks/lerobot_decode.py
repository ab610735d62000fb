"""LeRobot reader throughput against its floor (AV1 video and images in the parquet), and peak RSS vs length.

    .venv/bin/python benchmarks/lerobot_decode.py [--episodes 12] [--length 65] [--size 128] [--repeat 3]

Datasets come from fixtures/generate_lerobot.py (two cameras, size x size and 3/4 size x size; AV1 with
LeRobot's encoder defaults). The reader reads every frame with every camera and vector
(`LeRobotSource.iter_frames`). Floors, run in this process with passes interleaved, best pass kept:
  video   PyAV decoding every frame of the same mp4 files once, to rgb24 arrays;
  images  pyarrow reading the image columns and Pillow decoding every PNG once.
Peak RSS: a fresh process reads every frame of a dataset of E and 4E episodes (video layout).
With --lerobot-python (a venv holding lerobot, see fixtures/lerobot_written_by_lerobot/README.md), LeRobot's own
`LeRobotDataset(root)[i]` over every frame of the same sets is timed too, in that process, for reference.
"""

from __future__ import annotations

import argparse
import io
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
import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
from PIL import Image  # noqa: E402

from benchmarks.fresh import run_fresh  # noqa: E402
from benchmarks.timing import least_each  # noqa: E402
from fixtures.generate_lerobot import LeRobotFixture, generate  # noqa: E402
from oe_data import images  # noqa: E402
from oe_data.sources.lerobot import LeRobotSource  # noqa: E402


def add_dataset_options(ap: argparse.ArgumentParser, episodes: int | str = 12,
                        episodes_help: str | None = None) -> None:
    """The generated dataset's size and the repetitions, as both LeRobot benchmarks take them (--episodes: an int
    here, a str default for lerobot_convert.py's comma-separated lengths)."""
    ap.add_argument("--episodes", type=type(episodes), default=episodes, help=episodes_help)
    ap.add_argument("--length", type=int, default=65, help="frames per episode")
    ap.add_argument("--size", type=int, default=128, help="camera width in pixels")
    ap.add_argument("--repeat", type=int, default=3, help="interleaved repetitions; the best of each is kept")


def fixture(layout: str, episodes: int, length: int, size: int) -> LeRobotFixture:
    tasks = ("pick up the red block", "open the drawer", "push the switch")
    return LeRobotFixture(
        layout=layout, episodes=tuple(((tasks[e % 3], length),) for e in range(episodes)),
        cameras={"observation.images.top": (size, size), "observation.images.wrist": (size * 3 // 4, size)},
        episodes_per_file=max(episodes // 3, 1),
    )


def reader_seconds(root: Path) -> float:
    src = LeRobotSource(root)
    t = time.perf_counter()
    for _ in src.iter_frames(range(src.num_frames)):
        pass
    return time.perf_counter() - t


def video_floor_seconds(root: Path, encode: bool = False) -> float:
    """PyAV decoding every frame of `root`'s mp4 files once to rgb24 arrays (and JPEG-encoding each with `encode`)."""
    t = time.perf_counter()
    for path in sorted((root / "videos").rglob("*.mp4")):
        reformatter = VideoReformatter()
        with av.open(str(path)) as container:
            for frame in container.decode(container.streams.video[0]):
                array = reformatter.reformat(frame, format="rgb24").to_ndarray()
                if encode:
                    images.encode(array)
    return time.perf_counter() - t


def image_floor_seconds(root: Path) -> float:
    t = time.perf_counter()
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path, columns=["observation.images.top", "observation.images.wrist"])
        for name in table.column_names:
            for cell in table.column(name).to_pylist():
                with Image.open(io.BytesIO(cell["bytes"])) as img:
                    np.asarray(img.convert("RGB"))
    return time.perf_counter() - t


def peak_rss_mb(root: Path) -> tuple[float, float]:
    """(after open, after reading every frame) peak RSS (VmHWM) of a fresh process, MB."""
    body = ("from oe_data.sources.lerobot import LeRobotSource\n"
            "src = LeRobotSource(%r); a = hwm()\n"
            "n = sum(1 for _ in src.iter_frames(range(src.num_frames)))\n"
            "print(a, hwm(), n)") % str(root)
    out = run_fresh(body)
    return int(out[0]) / 1024, int(out[1]) / 1024


def lerobot_fps(python: str, root: Path) -> float:
    """Frames/s of LeRobot's own loader (`dataset[i]` for every i, PyAV backend), run by another interpreter."""
    code = (
        "import time; from lerobot.datasets.lerobot_dataset import LeRobotDataset\n"
        "ds = LeRobotDataset('bench/set', root=%r, video_backend='pyav'); ds[0]\n"
        "t = time.perf_counter(); [ds[i] for i in range(len(ds))]; print(len(ds) / (time.perf_counter() - t))"
    ) % str(root)
    out = subprocess.run([python, "-c", code], check=True, capture_output=True, text=True).stdout.split()
    return float(out[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_dataset_options(ap)
    ap.add_argument("--lerobot-python", help="an interpreter with lerobot installed: also time LeRobot's own loader")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="oe-lerobot-bench-"))
    try:
        video = generate(tmp / "video", fixture("v3-video", args.episodes, args.length, args.size))
        image = generate(tmp / "image", fixture("v3-image", args.episodes, args.length, args.size))
        frames = args.episodes * args.length
        runs = {"reader_video": lambda: reader_seconds(video), "floor_video": lambda: video_floor_seconds(video),
                "reader_image": lambda: reader_seconds(image), "floor_image": lambda: image_floor_seconds(image)}
        best = least_each(runs, args.repeat)  # each times itself, without opening the source
        long = generate(tmp / "long", fixture("v3-video", args.episodes * 4, args.length, args.size))
        rss = {"x1": peak_rss_mb(video), "x4": peak_rss_mb(long)}
        result = {
            "frames": frames,
            "cameras": [[args.size, args.size], [args.size * 3 // 4, args.size]],
            "reader_video_fps": round(frames / best["reader_video"], 1),
            "floor_video_fps": round(frames / best["floor_video"], 1),
            "ratio_video_vs_floor": round(best["floor_video"] / best["reader_video"], 3),
            "reader_image_fps": round(frames / best["reader_image"], 1),
            "floor_image_fps": round(frames / best["floor_image"], 1),
            "ratio_image_vs_floor": round(best["floor_image"] / best["reader_image"], 3),
            "peak_rss_mb": {k: {"after_open": round(a, 1), "after_read": round(b, 1)} for k, (a, b) in rss.items()},
            "peak_rss_ratio_x4_vs_x1": round(rss["x4"][1] / rss["x1"][1], 3),
        }
        if args.lerobot_python:
            result["lerobot_loader_video_fps"] = round(lerobot_fps(args.lerobot_python, video), 1)
            result["lerobot_loader_image_fps"] = round(lerobot_fps(args.lerobot_python, image), 1)
        print(json.dumps(result, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
