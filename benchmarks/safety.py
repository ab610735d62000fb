"""What the data-safety checks cost, as ratios against the unchecked work in the same process.

    .venv/bin/python benchmarks/safety.py [--src fixtures/calvin_tiny/training]

- open: ShardSet parts opened with size + schema + full structural validation, vs a bare memory-mapped read;
- frame_row: images checked against their crc32, vs the bare column reads (what the trainer does per step);
- verify, images: crc32 of every image (what verify does), vs decoding every image (the alternative), vs the
  sha256 of every shard file (what verify already did).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import pyarrow as pa  # noqa: E402

from benchmarks.timing import best  # noqa: E402
from oe_data import images  # noqa: E402
from oe_data.config import ConvertConfig  # noqa: E402
from oe_data.convert import convert  # noqa: E402
from oe_data.shards.files import sha256  # noqa: E402
from oe_data.shards.reader import ShardSet  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--src", type=Path, default=ROOT / "fixtures" / "calvin_tiny" / "training")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "shards"
        convert(args.src, out, ConvertConfig(subsets=("lang",), shard_size=200))
        manifest = ShardSet(out).manifest
        entries = manifest["shards"]["frames"]
        n = manifest["counts"]["frames"]

        bare_open = best(lambda: [pa.ipc.open_file(pa.memory_map(str(out / e["path"]))).read_all() for e in entries])
        checked_open = best(lambda: ShardSet(out)._frame_parts)
        ds = ShardSet(out)
        ids = [int(i) for i in ds.frame_indices]
        table, _ = ds._locate(ids[0])

        def bare_rows():
            for f in ids:
                t, row = ds._locate(f)
                {k: t.column(k)[row].as_py() for k in ("rgb_static", "rgb_gripper")}

        bare_row = best(bare_rows, repeat=20)
        checked_row = best(lambda: [ds.frame_row(f, ("rgb_static", "rgb_gripper")) for f in ids], repeat=20)
        blobs = [b for t in ds._frame_parts for k in ("rgb_static", "rgb_gripper") for b in t.column(k).to_pylist()]
        crc = best(lambda: [zlib.crc32(b) for b in blobs])
        decode = best(lambda: [images.decode(b) for b in blobs], repeat=2)
        sha = best(lambda: [sha256(out / e["path"]) for e in entries])
    print(f"{n} frames in {len(entries)} parts")
    print(f"open parts: checked {checked_open * 1e3:.1f} ms vs bare {bare_open * 1e3:.1f} ms "
          f"(x{checked_open / bare_open:.2f})")
    print(f"frame_row (2 images): checked {checked_row / n * 1e6:.1f} us vs bare {bare_row / n * 1e6:.1f} us "
          f"(x{checked_row / bare_row:.2f})")
    print(f"every image: crc32 {crc * 1e3:.1f} ms, decode {decode * 1e3:.1f} ms (decode / crc32 x{decode / crc:.0f}); "
          f"sha256 of the files {sha * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
