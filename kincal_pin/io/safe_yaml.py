"""YAML read with a loader of our own: plain data, bounded, never PyYAML's global loaders.

``xacro.load_yaml`` registers its unit tags (``!degrees``, ``!radians``, ``!millimeters`` ...)
on PyYAML's process-wide ``SafeLoader`` and evaluates their values with xacro's ``eval``, so
after one xacro load every ``yaml.safe_load`` of the process (the loop sidecar among them)
would evaluate such tags too. kincal_pin never calls those loaders. :class:`PlainLoader` is a
loader class of its own with its own constructor table, copied once from PyYAML's standard
tags, and the unit tags evaluated by :func:`kincal_pin.io.safe_eval.evaluate`; any other tag
is an error. The result is measured as :mod:`safe_eval` measures values, so an alias bomb
(a list of aliases of lists of aliases ...) is refused by its printed size, not built.
"""

from __future__ import annotations

import yaml
from yaml.composer import Composer
from yaml.constructor import ConstructorError, SafeConstructor
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import Resolver
from yaml.scanner import Scanner

from .safe_eval import Budget, UnsafeExpression, default_scope, evaluate, measure

#: the unit tags xacro's YAML knows, and their factor to SI units (xacro.ConstructUnits)
UNIT_TAGS = {"!radians": 1.0, "!degrees": 3.141592653589793 / 180.0, "!meters": 1.0,
             "!millimeters": 0.001, "!foot": 0.3048, "!inches": 0.0254}
#: PyYAML's standard tags that give plain data (not binary, not timestamps)
_STANDARD = ("null", "bool", "int", "float", "str", "seq", "map", "omap", "pairs", "set")
MAX_BYTES = 10_000_000


class YamlError(Exception):
    """A YAML document that is not plain, bounded data; the message says why (and the line)."""


class PlainLoader(Reader, Scanner, Parser, Composer, SafeConstructor, Resolver):
    """A safe loader with a constructor table of its own (never shared with PyYAML's)."""

    yaml_constructors: dict = {}
    yaml_multi_constructors: dict = {}
    budget: Budget | None = None

    def __init__(self, stream, budget: Budget | None = None):
        Reader.__init__(self, stream)
        Scanner.__init__(self)
        Parser.__init__(self)
        Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self.budget = budget or Budget()

    def construct_unit(self, node):
        text = self.construct_scalar(node)
        try:
            value = evaluate(str(text), scope=default_scope(), budget=self.budget)
        except (UnsafeExpression, ArithmeticError, TypeError, ValueError, NameError) as exc:
            shown = text if len(text) <= 60 else text[:57] + "..."
            raise ConstructorError(None, None, f"{node.tag}: {exc} (in {shown!r})",
                                   node.start_mark) from None
        if type(value) not in (int, float):
            raise ConstructorError(None, None, f"{node.tag} {text!r}: not a number",
                                   node.start_mark)
        return float(value) * UNIT_TAGS[node.tag]

    def construct_unknown(self, node):
        raise ConstructorError(None, None, f"tag {node.tag!r} is not allowed (plain data and "
                               f"the unit tags {', '.join(UNIT_TAGS)} only)", node.start_mark)


for _tag in _STANDARD:
    _key = "tag:yaml.org,2002:" + _tag
    PlainLoader.yaml_constructors[_key] = SafeConstructor.yaml_constructors[_key]
for _tag in UNIT_TAGS:
    PlainLoader.yaml_constructors[_tag] = PlainLoader.construct_unit
PlainLoader.yaml_constructors[None] = PlainLoader.construct_unknown


def loads(text: str, budget: Budget | None = None):
    """The plain data of one YAML document (None when empty).

    Raises:
        YamlError: a syntax error (with its line), a tag outside plain data and the unit
            tags, or a document over the size limits (an alias bomb).
    """
    if len(text) > MAX_BYTES:
        raise YamlError(f"{len(text)} characters: larger than the {MAX_BYTES} allowed")
    budget = budget or Budget()
    loader = PlainLoader(text, budget)
    try:
        data = loader.get_single_data()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise YamlError(f"{where}{' '.join(str(problem).split())}") from None
    except RecursionError:
        raise YamlError("nested too deeply") from None
    finally:
        loader.dispose()
    try:
        measure(data, budget)
    except UnsafeExpression as exc:
        raise YamlError(str(exc)) from None
    return data


def load_file(path, budget: Budget | None = None):
    """:func:`loads` of a file, read as UTF-8 (the caller has checked where it lies)."""
    with open(path, "rb") as fh:
        raw = fh.read(MAX_BYTES + 1)
    if len(raw) > MAX_BYTES:
        raise YamlError(f"larger than the {MAX_BYTES} bytes allowed")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise YamlError(f"not UTF-8 text (byte {exc.start})") from None
    return loads(text, budget)


__all__ = ["UNIT_TAGS", "PlainLoader", "YamlError", "load_file", "loads"]
