"""Object phrases of an annotation: a vocabulary {object: [phrases]}, matched whole-word, longest first."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

from oe_data.errors import ConfigError

_NAME = re.compile(r"^[a-z0-9_]+$")


@dataclass(frozen=True)
class Match:
    """One object phrase found in a text: text[start:end] names `object`."""

    object: str
    start: int
    end: int
    text: str


class Vocabulary:
    """Object -> phrases; `find` matches whole words, case-insensitively, the longest phrase first."""

    def __init__(self, phrases: Mapping[str, Sequence[str]]):
        self.phrases = {obj: tuple(p) for obj, p in phrases.items()}
        self._object_of: dict[str, str] = {}
        for obj, items in self.phrases.items():
            for phrase in items:
                self._object_of[_normal(phrase)] = obj
        # Longest first so that an alternation prefers "sliding door" to "door" at the same position.
        keys = sorted(self._object_of, key=lambda p: (-len(p), p))
        body = "|".join(r"\s+".join(map(re.escape, k.split())) for k in keys)
        self._pattern = re.compile(rf"(?<!\w)(?:{body})(?!\w)", re.IGNORECASE) if keys else None

    @property
    def objects(self) -> list[str]:
        return list(self.phrases)

    def find(self, text: str) -> list[Match]:
        """Every non-overlapping object phrase of `text`, left to right."""
        if self._pattern is None:
            return []
        return [Match(self._object_of[_normal(m.group())], m.start(), m.end(), m.group()) for m in self._pattern.finditer(text)]

    def split(self, text: str) -> list[str | Match]:
        """`text` cut into its verbatim text pieces (non-empty) and the object phrases between them."""
        out: list[str | Match] = []
        pos = 0
        for match in self.find(text):
            if match.start > pos:
                out.append(text[pos : match.start])
            out.append(match)
            pos = match.end
        if pos < len(text):
            out.append(text[pos:])
        return out


def _normal(phrase: str) -> str:
    return " ".join(phrase.lower().split())


def _object_name(name: str, aliases: Mapping[str, str]) -> str:
    key = name.strip().lower().replace(" ", "_")
    return aliases.get(key, key)


def read_vocabulary_file(path: str | Path, aliases: Mapping[str, str] | None = None) -> dict[str, list[str]]:
    """A user file {object: [phrases]} (or {object: phrase}); object names may be the source's `aliases`
    ("sliding door" -> slider; None: the default source's, CALVIN's)."""
    path = Path(path)
    aliases = default_aliases() if aliases is None else aliases
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError("vocabulary file is missing", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"vocabulary file cannot be read ({exc})", path) from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"vocabulary file is not valid JSON ({exc.msg}, line {exc.lineno} column {exc.colno})", path) from None
    if not isinstance(data, dict):
        raise ConfigError(f"vocabulary file must hold a JSON object {{object: [phrases]}}, got {type(data).__name__}", path)
    out: dict[str, list[str]] = {}
    owner: dict[str, str] = {}
    for key, value in data.items():
        phrases = [value] if isinstance(value, str) else value
        if not isinstance(phrases, list) or not all(isinstance(p, str) and p.strip() for p in phrases):
            raise ConfigError("phrases must be a list of non-empty strings", path, key)
        obj = _object_name(key, aliases)
        if not _NAME.match(obj):
            raise ConfigError(f"object name {key!r} must be letters, digits, spaces or underscores", path, key)
        for phrase in phrases:
            norm = _normal(phrase)
            if owner.get(norm, obj) != obj:
                raise ConfigError(f"phrase {phrase!r} is given for both {owner[norm]} and {obj}", path, key)
            owner[norm] = obj
        out.setdefault(obj, []).extend(phrases)
    return out


def merge(base: Mapping[str, Sequence[str]], extra: Mapping[str, Sequence[str]]) -> dict[str, tuple[str, ...]]:
    """`base` extended by `extra`; a phrase in `extra` moves to its object there (the user's word wins)."""
    moved = {_normal(p) for items in extra.values() for p in items}
    out = {obj: [p for p in items if _normal(p) not in moved] for obj, items in base.items()}
    for obj, items in extra.items():
        first: dict[str, str] = {}
        for p in items:
            first.setdefault(_normal(p), p)  # a phrase given twice keeps its first spelling
        out.setdefault(obj, []).extend(first.values())
    return {obj: tuple(items) for obj, items in out.items() if items}


def default_vocabulary() -> dict[str, tuple[str, ...]]:
    """The vocabulary used when the source gives none: CALVIN's (oe_data/sources/calvin/vocabulary.py)."""
    from oe_data.sources.calvin.vocabulary import VOCABULARY

    return VOCABULARY


def default_aliases() -> dict[str, str]:
    """The object-name aliases that go with default_vocabulary(): CALVIN's."""
    from oe_data.sources.calvin.vocabulary import ALIASES

    return ALIASES


def load_vocabulary(path: str | None = None, base: Mapping[str, Sequence[str]] | None = None,
                    aliases: Mapping[str, str] | None = None) -> Vocabulary:
    """`base` (the source's vocabulary, its object names' `aliases`; both default_...() when base is None),
    extended by the user's JSON file at `path`."""
    if base is None:
        base = default_vocabulary()
        if aliases is None:
            aliases = default_aliases()
    if path is None:
        return Vocabulary(base)
    if aliases is None:  # a given base without aliases has none (not read_vocabulary_file's default, CALVIN's)
        aliases = {}
    return Vocabulary(merge(base, read_vocabulary_file(path, aliases)))
