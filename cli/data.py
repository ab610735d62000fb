"""oe-data: convert CALVIN or LeRobot datasets into open-ended instruction shards, and inspect or verify the result."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from cli.common import guarded, make_app, out_console, progress_bar, split_list
from cli.data_objects import objects_app
from cli.data_preview import preview
from cli.options import Opt, Values, from_dataclasses
from oe_data.config import SUBSETS, ConvertConfig
from oe_data.convert import RunOptions
from oe_data.pairs import parse_pairs

app = make_app("Turn language-annotated robot episodes (CALVIN, LeRobot) into open-ended multimodal instruction "
               "shards.")


def _fractions(text: str, default: dict[str, float]) -> dict[str, float]:
    """'0.3' (every subset) or 'lang=0.4,vgr=0.2' (the others keep their default) -> a fraction per subset."""
    pairs = parse_pairs(text, "--fraction")
    every = pairs.pop("*", None)
    return (dict(default) if every is None else {s: every for s in SUBSETS}) | pairs


def _show_fractions(default: dict[str, float]) -> str:
    values = set(default.values())
    return f"{values.pop():g} each" if len(values) == 1 else ",".join(f"{s}={v:g}" for s, v in default.items())


# How the ConvertConfig and RunOptions fields differ on the command line from their names, types and defaults.
CONVERT_OPTIONS = {
    "subsets": Opt(type=str, parse=lambda text, _: split_list(text), show=",".join,
                   note="Comma-separated, from: " + ", ".join(SUBSETS) + "."),
    "fractions": Opt(flags=("--fraction",), type=Optional[str], parse=_fractions, show=_show_fractions,
                     note="One number for all, or per subset: lang=0.4,vgr=0.2."),
    "objects": Opt(type=Optional[Path]),
    "vocabulary": Opt(type=Optional[Path]),
    "cameras": Opt(type=Optional[str], parse=lambda text, _: split_list(text), show=lambda v: "every camera",
                   note="Comma-separated camera names, e.g. observation.images.top,observation.images.wrist."),
}


@app.command()
@from_dataclasses(ConvertConfig, RunOptions, options=CONVERT_OPTIONS)
def convert(
    src: Path = typer.Argument(..., help="A CALVIN split folder (training/, validation/) or a root holding both, or a LeRobot dataset root."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder. A CALVIN root gives OUT/training and OUT/validation."),
    values: Values = None,
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Convert SRC into sharded Arrow (frames stored once, samples referencing them) and a manifest."""
    from oe_data.convert import convert as run_convert

    def go():
        config, run = values.build(ConvertConfig), values.build(RunOptions)
        with progress_bar() as update:
            return run_convert(src, out, config, run, update)

    manifests = guarded(go, debug)
    for name, m in manifests.items():
        counts = ", ".join(f"{s} {n}" for s, n in m["counts"]["samples"].items())
        where = Path(out) / name if len(manifests) > 1 else Path(out)
        typer.echo(f"{name}: {m['counts']['frames']} frames, samples: {counts} -> {where}")
        if "skipped_items_count" in m:  # --on-error skip
            n = m["skipped_items_count"]
            typer.echo(f"{name}: skipped {n['total']} items ({n['frame']} frames, {n['sample']} samples); "
                       f"listed in {where / 'manifest.json'} skipped_items")


@app.command()
def info(path: Path = typer.Argument(..., help="A source (CALVIN split or root, LeRobot dataset root) or a shard set (or a folder of them)."),
         cameras: Optional[str] = typer.Option(None, help="Cameras of a LeRobot source to describe (comma-separated; default every one)."),
         debug: bool = typer.Option(False, help="Show tracebacks.")) -> None:
    """Tasks, windows, scenes, cameras and vectors of a source, or the subset counts of a shard set."""
    from oe_data.info import is_shard_path, shard_info, source_info

    shards = is_shard_path(path)
    chosen = split_list(cameras) if cameras else None
    data = guarded(lambda: shard_info(path) if shards else source_info(path, chosen), debug)
    for name, d in data.items():
        table = Table(title=f"{name} ({d['path']})")
        if shards:
            subsets = [s for s in SUBSETS if s in d["samples"]]
            table.add_column("task")
            for s in subsets:
                table.add_column(s, justify="right")
            tasks = sorted({t for s in subsets for t in d["tasks"][s]})
            for t in tasks:
                table.add_row(t or "(vgr segment)", *[str(d["tasks"][s].get(t, 0)) for s in subsets])
            table.add_row("[bold]total", *[f"[bold]{d['samples'][s]}" for s in subsets])
            table.add_row("skipped", *[str(d["skipped"][s]) for s in subsets])
            out_console.print(table)
            out_console.print(f"frames {d['frames']}, scenes {', '.join(d['scenes']) or 'none'}, {d['bytes'] / 1e6:.1f} MB, "
                              f"source {d['source']} ({d['kind']})")
            for subset, why in d["not_built"].items():
                out_console.print(f"{subset} not built: {why}", markup=False)
            if d.get("objects"):
                b = d["objects"]
                statuses = ", ".join(f"{n} {s}" for s, n in b["statuses"].items())
                origin = f"from {b['from']}" if b["from"] else f"{b['frames_per_scene']} frames per scene"
                usable = sum(1 for n in b["usable_per_object"].values() if n)
                out_console.print(f"object bank: {b['crops']} crops ({statuses}) of {usable} objects, {origin}",
                                  markup=False)
        else:
            table.add_column("task")
            table.add_column("windows", justify="right")
            for t, n in d["tasks"].items():
                table.add_row(t, str(n))
            out_console.print(table)
            scenes = ", ".join(f"{s} {n}" for s, n in d["frames_per_scene"].items() if s)
            out_console.print(f"{d['kind']}: frames {d['frames']} in {d['episodes']} episodes" + (f" ({scenes})" if scenes else "")
                              + f"; {d['windows']} annotated windows; {d['fps']:g} fps")
            cameras = ", ".join(f"{n} {'x'.join(map(str, shape))}" for n, shape in d["cameras"].items())
            vectors = ", ".join(f"{n} {dim}" for n, dim in d["vectors"].items())
            out_console.print(f"cameras: {cameras}; vectors: {vectors}", markup=False)
            objects = ", ".join(d["vocabulary"]) or "none"
            out_console.print(f"VOS objects (from the {d['vocabulary_from']}): {objects}", markup=False)


@app.command()
def verify(path: Path = typer.Argument(..., help="A shard set folder, or a converted root holding several."),
           images: int = typer.Option(32, help="How many images to decode as a spot check (per shard set)."),
           debug: bool = typer.Option(False, help="Show tracebacks.")) -> None:
    """Check manifest, checksums, schemas, that every frame reference resolves and that images decode."""
    from oe_data.shards.manifest import shard_roots
    from oe_data.verify import verify as run_verify

    reports = guarded(lambda: [run_verify(root, images) for root in shard_roots(path)], debug)
    for report in reports:
        samples = ", ".join(f"{s} {n}" for s, n in report.samples.items())
        typer.echo(f"ok: {report.root}: {report.files} files, {report.frames} frames, samples: {samples}; "
                   f"{report.references} frame references resolved, {report.images_decoded} images decoded")


app.command()(preview)
app.add_typer(objects_app, name="objects")


def main() -> None:
    app()


if __name__ == "__main__":
    main()
