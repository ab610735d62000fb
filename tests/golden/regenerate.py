"""Rebuild the golden shard set and suite from fixtures/calvin_tiny: `python -m tests.golden.regenerate`.

Run it on purpose, after a format change, and commit the result with the reason (tests/golden/README.md). The
tests (tests/test_golden.py) rebuild both the same way and compare every data file byte for byte; manifests are
compared after `normalise`, which blanks what depends on the machine rather than on the format.
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).resolve().parent
FIXTURE = ROOT / "fixtures" / "calvin_tiny"
SUBSETS = ("lang", "vos", "oif", "vdl", "vgr")
# What depends on where and with what it ran, not on the format: blanked in both manifests before comparing.
MACHINE_FIELDS = (("source", "path"), ("identity", "environment"), ("no_simulator",))
BLANK = "<machine-specific: blanked by tests/golden/regenerate.py normalise>"


def make_shards(out: Path) -> dict:
    """The fixture's validation split, one sample per subset, arrow + mcap, small JPEGs (~1 MB in all)."""
    from oe_data.config import ConvertConfig
    from oe_data.convert import convert

    config = ConvertConfig(fractions={s: 0.05 for s in SUBSETS}, segment_length=8, jpeg_quality=10,
                           oif_style="plain", format="both")
    return convert(FIXTURE / "validation", out, config)


def make_suite(out: Path) -> dict:
    """The fixture's base suite, 2 sequences of every type, on the fallback path (the fixture cannot build
    calvin_env, so the bytes are the same whether or not it is installed)."""
    from oe_bench.build import build_suite
    from oe_bench.build_config import BuildConfig

    return build_suite(FIXTURE, out, BuildConfig(num_sequences=2, allow_fallback=True, jpeg_quality=30))


MAKERS = {"shards": make_shards, "suite": make_suite}


def normalise(manifest: dict) -> dict:
    """The manifest with MACHINE_FIELDS blanked (where present)."""
    out = json.loads(json.dumps(manifest))
    for path in MACHINE_FIELDS:
        node = out
        for key in path[:-1]:
            node = node.get(key) if isinstance(node, dict) else None
        if isinstance(node, dict) and path[-1] in node:
            node[path[-1]] = BLANK
    return out


def data_files(root: Path) -> list[str]:
    """Every file of an output folder but its manifest, as sorted relative paths."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file() and p.name != "manifest.json")


def regenerate(name: str) -> Path:
    """Build `name` in a scratch folder, then replace GOLDEN/name with its data files and normalised manifest."""
    target = GOLDEN / name
    with tempfile.TemporaryDirectory() as tmp:
        built = Path(tmp) / name
        MAKERS[name](built)
        if target.exists():
            shutil.rmtree(target)
        for rel in data_files(built):
            (target / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(built / rel, target / rel)
        manifest = normalise(json.loads((built / "manifest.json").read_text()))
        (target / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return target


def main(argv: list[str]) -> int:
    names = argv or list(MAKERS)
    unknown = [n for n in names if n not in MAKERS]
    if unknown:
        print(f"error: unknown golden set(s) {', '.join(unknown)}; choose {', '.join(MAKERS)}", file=sys.stderr)
        return 2
    for name in names:
        target = regenerate(name)
        size = sum(p.stat().st_size for p in target.rglob("*") if p.is_file())
        print(f"{name}: {len(data_files(target))} data files, {size / 1e6:.2f} MB -> {target.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
