"""An object vocabulary extracted from task texts, for sources that bring none (e.g. LeRobot without --vocabulary).

The rule, kept simple and deterministic: in each text (lower case), the words after a determiner ("the", "a",
"an") up to the next stop word (a preposition, conjunction or pronoun) or punctuation, at most three words, form a
noun phrase. A phrase is an object when it recurs across two or more distinct texts, or when it is a colour + noun
pair ("red block"); phrases ending in a place word ("the left",
"the top") are dropped. Objects are named by their words
joined with "_" and sorted; each object's one phrase is the words themselves.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

DETERMINERS = frozenset({"the", "a", "an"})
STOP = frozenset({"to", "into", "onto", "on", "in", "inside", "of", "from", "with", "and", "or", "then", "at", "by",
                  "off", "up", "down", "over", "under", "behind", "near", "next", "until", "it", "its", "that",
                  "which", "so", "while", "for", "out", "above", "below", "towards", "toward", "is", "are"})
PLACES = frozenset({"left", "right", "top", "bottom", "side", "middle", "center", "centre", "front", "back", "edge",
                    "corner", "way", "end", "other", "same", "first", "second", "last"})
COLOURS = frozenset({"red", "blue", "green", "yellow", "pink", "purple", "orange", "black", "white", "grey", "gray",
                     "brown", "cyan", "magenta"})
MAX_WORDS = 3
_WORD = re.compile(r"[a-z]+|[^a-z\s]")


def noun_phrases(text: str) -> list[str]:
    """The phrases of one text: words after a determiner up to a stop word or punctuation (at most MAX_WORDS)."""
    tokens = _WORD.findall(text.lower())
    out = []
    for i, token in enumerate(tokens):
        if token not in DETERMINERS:
            continue
        words = []
        for word in tokens[i + 1 : i + 1 + MAX_WORDS]:
            if not word.isalpha() or word in STOP or word in DETERMINERS:
                break
            words.append(word)
        if words and words[-1] not in PLACES:
            out.append(" ".join(words))
    return out


def extract_vocabulary(texts: Iterable[str]) -> dict[str, tuple[str, ...]]:
    """{object: (phrase,)} of the noun phrases that recur across distinct texts or pair a colour with a noun."""
    seen: dict[str, set[str]] = {}
    for text in dict.fromkeys(texts):
        for phrase in noun_phrases(text):
            seen.setdefault(phrase, set()).add(text)
    kept = [p for p, where in seen.items() if len(where) > 1 or (p.split()[0] in COLOURS and len(p.split()) > 1)]
    return {p.replace(" ", "_"): (p,) for p in sorted(kept)}
