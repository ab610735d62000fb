"""CALVIN's object vocabulary: the phrases its annotations use for each object, and the aliases of their names."""

from __future__ import annotations

from oe_data.sources.calvin.names import ALIASES  # the other names a user vocabulary file may give an object

# The phrases CALVIN's 389 training sentences (FACTS §3.1) and 34 evaluation sentences (§3.2) use for each
# object, plus a few plain synonyms. "the block" / "the object" / "the handle" name no particular object and
# stay text. "cabinet" and "shelf" always mean the sliding cabinet in CALVIN's sentences ("the cabinet
# drawer" is matched first, being longer).
VOCABULARY: dict[str, tuple[str, ...]] = {
    "red_block": ("red block", "red cube"),
    "blue_block": ("blue block", "blue cube"),
    "pink_block": ("pink block", "pink cube"),
    "drawer": ("cabinet drawer", "drawer"),
    "slider": ("sliding cabinet", "sliding door", "slider", "door", "cabinet", "shelf"),
    "lightbulb": ("light bulb", "lightbulb", "yellow light", "yellow lamp", "bulb"),
    "led": ("led light", "led lamp", "green light", "green lamp", "led"),
    "switch": ("light switch", "switch"),
    "button": ("button",),
}

__all__ = ["ALIASES", "VOCABULARY"]
