"""KEY=VALUE words of the CLI (--rig, --correction, --model-error): one parser, one set of messages."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

from .errors import Rest2restError


def parse_pairs(items: Iterable[str], option: str, convert: Mapping[str, Callable[[str], object]],
                expected: Mapping[str, str] | None = None, form: str = "KEY=VALUE") -> dict:
    """{key: convert[key](value)} of the words "KEY=VALUE" of `option`.  A word without "=", a key
    convert does not know, a key given twice or a value its converter refuses (ValueError) is a
    one-line error naming the option and the key; expected[key] says what a value must be (default
    a number), form how a word is written (KEY=VALUE, NAME=STD)."""
    key_word = form.partition("=")[0]
    values: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or key not in convert:
            raise Rest2restError(f"{option}: expected {form} with {key_word} one of {', '.join(convert)}, got {item!r}")
        if key in values:
            raise Rest2restError(f"{option}: {key} given twice")
        try:
            values[key] = convert[key](text)
        except ValueError:
            raise Rest2restError(f"{option}: {key}: expected {(expected or {}).get(key, 'a number')}, got {text!r}") from None
    return values
