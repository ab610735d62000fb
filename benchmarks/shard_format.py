"""What the shard-format codecs and --on-error skip cost, as ratios against a baseline in the same process.

    .venv/bin/python benchmarks/shard_format.py [--src fixtures/calvin_tiny/validation]

- frame: ShardSet.frame (schema.frame_from_row: crc32 check, decode, vectors) over every frame, vs the floor:
  the same rows' images decoded with images.decode and nothing else;
- on_error: a conversion with --on-error skip on clean data (the bookkeeping: provenance per sample, the check
  for samples to drop) vs the default fail, same config, one worker (in this process).

Times are this process's CPU time (time.process_time), so that load from other processes on a shared machine
counts less (the fsyncs' waiting is not in them).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from benchmarks.timing import best, best_each  # noqa: E402
from oe_data import images  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.convert import RunOptions, convert  # noqa: E402
from oe_data.shards.reader import ShardSet  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--src", default=str(ROOT / "fixtures" / "calvin_tiny" / "validation"))
    args = parser.parse_args()
    config = ConvertConfig(subsets=("lang", "vdl", "vgr"))
    with tempfile.TemporaryDirectory() as tmp:
        def run(mode: str):
            passes = itertools.count()  # a fresh output folder per pass: fail0, fail1, ...
            return lambda: convert(args.src, Path(tmp) / f"{mode}{next(passes)}", config, RunOptions(on_error=mode))

        # interleaved, so that load from elsewhere falls on both alike
        times = best_each({mode: run(mode) for mode in ("fail", "skip")}, 3, time.process_time)
        fail, skip = times["fail"], times["skip"]
        ds = ShardSet(next(Path(tmp).glob("fail*")))
        ids = [int(i) for i in ds.frame_indices]
        table_rows = {i: ds.frame_row(i, tuple(ds.camera_names)) for i in ids}
        floor = best(lambda: [images.decode(r[c]) for r in table_rows.values() for c in ds.camera_names],
                     3, time.process_time)
        frame = best(lambda: [ds.frame(i) for i in ids], 3, time.process_time)
    print(f"frame: {len(ids)} frames, ShardSet.frame {frame * 1e3:.1f} ms vs decode only {floor * 1e3:.1f} ms: "
          f"{frame / floor:.2f}x")
    print(f"on_error: convert skip {skip:.2f} s vs fail {fail:.2f} s: {skip / fail:.2f}x")


if __name__ == "__main__":
    main()
