"""Resources that subsets share (the VOS object pool, the OIF renderer): prepared once, loaded per worker.

Each subset names what it needs (Subset.needs); RESOURCES says how each named resource is checked, prepared
on the driver (files it writes into the shard set) and loaded in a worker.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from oe_data.config import ConvertConfig
from oe_data.subsets import registry


def _check_objects(config: ConvertConfig) -> None:
    if config.objects is not None:
        from oe_data.objects.bank import read_bank_crops

        read_bank_crops(Path(config.objects))


def _prepare_objects(split, out: Path, config: ConvertConfig, progress=None) -> dict[str, dict]:
    from oe_data.objects.bank import build_bank, copy_bank

    if config.objects is not None:
        return copy_bank(Path(config.objects), out)
    return build_bank(split, out, config, progress=progress)


def _load_objects(out: Path, config: ConvertConfig, split=None) -> Any:
    from oe_data.objects.bank import load_bank

    return load_bank(out, config, split)


def _load_text_renderer(out: Path, config: ConvertConfig, split=None) -> Any:
    from oe_data.render.text import TextRenderer, TextStyleConfig

    return TextRenderer(TextStyleConfig(style=config.oif_style))


@dataclass(frozen=True)
class Resource:
    """How one shared resource is checked (before the output folder is touched), prepared and loaded."""

    load: Callable[[Path, ConvertConfig, Any], Any]  # worker side: (out, config, the job's source)
    check: Callable[[ConvertConfig], None] | None = None
    prepare: Callable[..., dict[str, dict]] | None = None  # driver side; returns shard entries written


RESOURCES = {
    "objects": Resource(_load_objects, _check_objects, _prepare_objects),
    "text_renderer": Resource(_load_text_renderer),
}


def needed(config: ConvertConfig) -> list[str]:
    """The resources the selected subsets need, each once, in the subsets' order."""
    out: list[str] = []
    for subset in config.subsets:
        out += [name for name in registry.get(subset).needs if name not in out]
    return out


def check_resources(config: ConvertConfig) -> None:
    """Before the output folder is touched: what the resources read must be there (e.g. --objects FROM's bank)."""
    for name in needed(config):
        if RESOURCES[name].check is not None:
            RESOURCES[name].check(config)


def prepare_resources(split, out: Path, config: ConvertConfig, progress=None) -> dict[str, dict]:
    """Driver side, before any job: build what builders need; returns shard entries written (e.g. objects/)."""
    files: dict[str, dict] = {}
    for name in needed(config):
        if RESOURCES[name].prepare is not None:
            files.update(RESOURCES[name].prepare(split, out, config, progress))
    return files


_LOADED: dict[tuple[str, str], dict[str, Any]] = {}


def load_resources(out: Path, config: ConvertConfig, split=None) -> dict[str, Any]:
    """Worker side: the resources of one conversion (`split`: its source), loaded once per process."""
    key = (str(out), config.digest())
    if key not in _LOADED:
        _LOADED[key] = {name: RESOURCES[name].load(Path(out), config, split) for name in needed(config)}
    return _LOADED[key]
