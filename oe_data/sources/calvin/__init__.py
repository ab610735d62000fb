"""CALVIN as a source plug-in: split reader (split.py), shapes, scene logic (names, camera, scene, model), vocabulary."""

from oe_data.sources.calvin.split import (
    ANNOTATIONS,
    SPLITS,
    VALIDATION_SCENE,
    CalvinSplit,
    Episode,
    is_calvin_path,
    is_split_folder,
    open_calvin,
)

__all__ = ["ANNOTATIONS", "SPLITS", "VALIDATION_SCENE", "CalvinSplit", "Episode", "is_calvin_path", "is_split_folder", "open_calvin"]
