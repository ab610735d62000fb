"""Detector name -> implementation. A new detector is one module in this folder and one line here."""

from __future__ import annotations

import importlib
from pathlib import Path

from oe_data.detect.base import Detector
from oe_data.errors import ConfigError
from oe_data.hub import check_hub_model, is_cached

DETECTORS = {
    "scene-state": "oe_data.detect.scene_state:SceneStateDetector",
    "owlv2": "oe_data.detect.owlv2:Owlv2Detector",
    "grounding-dino": "oe_data.detect.grounding_dino:GroundingDinoDetector",
}
# Detectors that need weights (a model id or a local path); cross-checked against the scene model where a source has one.
OPEN_VOCABULARY = ("owlv2", "grounding-dino")


def make_detector(name: str, model: str | None = None, device: str | None = None, scene_model=None) -> Detector:
    """Build the detector `name`; `model` (id or local path) and `device` only for open-vocabulary ones, the source's
    `scene_model` for scene-state (default: CALVIN's)."""
    if name not in DETECTORS:
        raise ConfigError(f"unknown detector '{name}'; choose from {', '.join(DETECTORS)}")
    module, cls = DETECTORS[name].split(":")
    factory = getattr(importlib.import_module(module), cls)
    if name not in OPEN_VOCABULARY:
        if model is not None:
            raise ConfigError(f"detector '{name}' takes no model (got --detector-model {model})")
        return factory() if scene_model is None else factory(model=scene_model)
    return factory.load(model, device=device)


def resolve_model(model: str | None, default: str) -> str:
    """A local folder or a hub id; a path-like `model` that does not exist is a ConfigError."""
    if model is None:
        return default
    path = Path(model).expanduser()
    if path.exists():
        if not path.is_dir():
            raise ConfigError("model path is not a folder (save_pretrained writes one)", path)
        return str(path)
    looks_like_path = model.startswith(("/", ".", "~")) or "\\" in model or model.count("/") > 1
    if looks_like_path:
        raise ConfigError("model path does not exist", path)
    return model


def check_model(name: str, model: str | None) -> str:
    """The model an open-vocabulary detector will load, checked in seconds: a local folder, a cached hub id, or a hub
    id with the hub reachable (transformers would otherwise retry for minutes offline)."""
    module = DETECTORS[name].split(":")[0]
    source = resolve_model(model, importlib.import_module(module).DEFAULT_MODEL)
    if not Path(source).is_dir():
        check_hub_model(source, "--detector-model")
    return source


def load_pretrained(model_cls, processor_cls, source: str):
    """(model, processor) from a hub id or local folder; a ConfigError when transformers cannot load them.

    A cached hub id loads from the cache only: no network round trips, and the same weights on every run."""
    local = not Path(source).is_dir() and is_cached(source)
    try:
        return (model_cls.from_pretrained(source, local_files_only=local),
                processor_cls.from_pretrained(source, local_files_only=local))
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise load_error(source, exc) from None


def load_error(model: str, exc: Exception) -> ConfigError:
    """One line for a model that transformers cannot load (not cached offline, wrong kind, corrupt)."""
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return ConfigError(f"cannot load model ({first})", model)


def torch_device(device: str | None) -> str:
    """`device`, or cuda when a GPU is present, else cpu."""
    import torch

    if device is None:
        return "cuda" if torch.cuda.is_available() else "cpu"
    try:
        dev = torch.device(device)
    except RuntimeError as exc:
        raise ConfigError(f"unknown device '{device}' ({exc})") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device '{device}' asked for but no CUDA GPU is available")
    return str(dev)
