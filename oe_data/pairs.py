"""The one parser of `name=value` lists given on the command line ('lang=1,vos=0.5'), shared by every tool."""

from __future__ import annotations

from oe_data.errors import ConfigError

ANY = "*"  # the name a bare number is filed under (the caller applies it to every name)


def parse_pairs(text: str | None, what: str, bare: str = "number", value: str = "NUMBER") -> dict[str, float]:
    """'a=1, b=0.5' -> {'a': 1.0, 'b': 0.5}, in the given order; one-line ConfigErrors naming the option `what`.

    A part without '=' is, with bare="number", a value for every name (filed under ANY), and with bare="name" a
    name of value 1. Empty parts are skipped; a name given twice is an error. `value` names the value in errors.
    """
    out: dict[str, float] = {}
    for part in (text or "").split(","):
        part = part.strip()
        if not part:
            continue
        name, sep, number = part.partition("=")
        if not sep:
            name, number = (ANY, part) if bare == "number" else (part, "1")
        name = name.strip()
        if name in out:
            raise ConfigError(f"{what}: {'a bare number' if name == ANY else repr(name)} is given twice; give each once")
        try:
            out[name] = float(number)
        except ValueError:
            raise ConfigError(f"{what}: '{part}' is not NAME={value}") from None
    return out
