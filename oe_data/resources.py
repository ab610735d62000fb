"""Resources that subsets share (the VOS object pool, the OIF renderer): prepared once, loaded per worker.

Each subset names what it needs (Subset.needs); RESOURCES says how each named resource is checked, prepared
on the driver (files it writes into the shard set) and loaded in a worker.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from oe_data.config import ConvertConfig
from oe_data.errors import ConfigError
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


def _objects_unavailable(split, config: ConvertConfig) -> str | None:
    """Why no object crops can be made: they need a reused bank (--objects), or a detector that can run over the
    frames: scene-state needs the source's scene model, an open-vocabulary detector its weights. Weights that cannot
    be loaded are a ConfigError where the source has a scene model (the user chose the detector over scene-state)."""
    from oe_data.detect.registry import OPEN_VOCABULARY, check_model

    if config.objects is not None:
        return None
    if config.detector not in OPEN_VOCABULARY:
        if split.scene_model is not None:
            return None
        return (f"the scene-state detector needs a simulator scene model and this {split.metadata()['kind']} source "
                "has none; VOS here takes an open-vocabulary detector with weights (--detector owlv2|grounding-dino "
                "--detector-model PATH)")
    try:
        check_model(config.detector, config.detector_model)
    except ConfigError as exc:
        if split.scene_model is not None:
            raise
        return f"no {config.detector} weights to run ({exc}); give --detector-model PATH"
    return None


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
    # Why this source cannot give it with this config (its subsets are then not built), or None.
    unavailable: Callable[[Any, ConvertConfig], str | None] | None = None


RESOURCES = {
    "objects": Resource(_load_objects, _check_objects, _prepare_objects, _objects_unavailable),
    "text_renderer": Resource(_load_text_renderer),
}


def needed(config: ConvertConfig) -> list[str]:
    """The resources the selected subsets need, each once, in the subsets' order."""
    out: list[str] = []
    for subset in config.subsets:
        out += [name for name in registry.get(subset).needs if name not in out]
    return out


def why_unavailable(name: str, split, config: ConvertConfig) -> str | None:
    """Why resource `name` cannot be prepared from `split` with `config`, or None."""
    check = RESOURCES[name].unavailable
    return None if check is None else check(split, config)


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
