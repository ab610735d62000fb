"""oe-data objects: review the VOS object bank of a shard set (contact sheet) and reject bad crops."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from cli.common import guarded, make_app, split_list

objects_app = make_app("Review the VOS object bank of a shard set: a contact sheet of its crops, and rejecting bad "
                       "ones.")


@objects_app.command()
def review(
    shards: Path = typer.Argument(..., help="A shard set folder (converted with the vos subset)."),
    out: Path = typer.Option(..., "--out", "-o", help="PNG to write: one section per object, crop ids under each crop."),
    objects: Optional[str] = typer.Option(None, help="Comma-separated objects to show (default: all)."),
    status: str = typer.Option("ok,flagged,rejected", help="Comma-separated statuses to show."),
    columns: int = typer.Option(8, help="Crops per row."),
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Draw a contact sheet of the object bank; the border colour is the status (green ok, orange flagged, red rejected)."""
    from oe_data.objects.review import SheetLayout, contact_sheet

    wanted = None if objects is None else split_list(objects)
    lay = SheetLayout(columns=max(1, columns))
    summary = guarded(lambda: contact_sheet(shards, out, wanted, split_list(status), lay), debug)
    total = sum(sum(c.values()) for c in summary.values())
    per = ", ".join(f"{obj} {sum(c.values())}" for obj, c in summary.items())
    typer.echo(f"{out}: {total} crops ({per or 'none'})")


@objects_app.command()
def reject(
    shards: Path = typer.Argument(..., help="A shard set folder."),
    ids: List[str] = typer.Argument(..., help="Crop ids to reject, as printed on the contact sheet (e.g. red_block-000123-0)."),
    debug: bool = typer.Option(False, help="Show tracebacks."),
) -> None:
    """Mark crops rejected so that no later build uses them (rewrites the objects part and manifest.json atomically)."""
    from oe_data.objects.review import reject as run_reject, status_counts

    newly, counts = guarded(lambda: (run_reject(shards, ids), status_counts(shards)), debug)
    typer.echo(f"rejected {len(newly)} crop(s) ({len(set(ids)) - len(newly)} already rejected); bank now "
               + ", ".join(f"{n} {s}" for s, n in counts.items()))
