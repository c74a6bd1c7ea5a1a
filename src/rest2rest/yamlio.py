"""YAML as users write it: numbers such as 1e-3 are numbers, and a key given twice is an error.

PyYAML follows YAML 1.1, which reads 1e-3 and 1.0e300 (no dot, or no sign in the exponent) as
text; YAML 1.2 and every user read them as floats.  PyYAML also keeps the last of two equal keys
silently.  Every YAML file the project reads goes through `load`.
"""

from __future__ import annotations

import re

import yaml

from .errors import Rest2restError

# YAML 1.2's float, less what 1.1 already reads (the resolver keeps ints and 1.1's floats).
_FLOAT = re.compile(r"^[-+]?(?:\d[\d_]*(?:\.\d*)?|\.\d+)[eE][-+]?\d+$")


class _Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 floats and duplicate keys refused."""

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} given twice (lines {seen[key] + 1} and {key_node.start_mark.line + 1})",
                    key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def load(text: str, source: str):
    """The YAML document in text; a syntax error or a duplicate key is a one-line error naming source."""
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise Rest2restError(f"{source}: not valid YAML{where}: {problem}") from None


def numbers(value):
    """value with every text leaf that YAML 1.2 reads as a number made that number (1e-3 from a
    YAML 1.1 reader, '0.7' from Snakemake's --config), recursively; other text stays text."""
    if isinstance(value, dict):
        return {k: numbers(v) for k, v in value.items()}
    if isinstance(value, list):
        return [numbers(v) for v in value]
    if isinstance(value, str):
        try:
            read = load(value, "value")
        except Rest2restError:
            return value
        return read if isinstance(read, (int, float)) and not isinstance(read, bool) else value
    return value
