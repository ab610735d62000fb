"""`oe-data preview`: contact sheets of a shard set or of a source's raw annotations (registered in cli/data.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cli.common import guarded


def preview(
    path: Path = typer.Argument(..., help="A shard set (shows its samples) or a CALVIN split / dataset root (shows its annotations)."),
    out: Path = typer.Option(Path("preview.png"), "--out", "-o", help="PNG to write; with several subsets, one <stem>-<subset>.png each."),
    subset: Optional[str] = typer.Option(None, help="Subset(s) to show, comma-separated, or all (default: every subset present)."),
    n: int = typer.Option(8, "--n", help="Samples (or annotation windows) per sheet."),
    seed: int = typer.Option(0, help="Seed of the choice of samples."),
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Draw a contact sheet: first observation, the instruction as it reads (text and images), rel_actions."""
    from oe_data.preview import preview as run_preview

    for written in guarded(lambda: run_preview(path, out, subset, n, seed), debug):
        typer.echo(f"wrote {written}")
