"""An expression evaluator with no way out by construction: values are plain data only.

Robot descriptions are untrusted input, and xacro evaluates ``${...}`` and ``$(eval ...)``
with Python's ``eval``. This module is the interpreter kincal_pin uses instead. Its safety
does not rest on a list of forbidden names (a sandbox that blocks names can be walked
around) but on what a value can be:

- **Values are plain data**: ``None``, booleans, integers, floats, strings, and lists,
  tuples, dicts and sets of them. Nothing else ever becomes a value: not a function, not a
  method, not a namespace, not a type, not a module. A name that resolves to anything else
  (xacro's ``python`` dict of builtins, ``math``, a macro block) is refused as a value.
- **Calls only by literal name** to a fixed table of pure functions (:data:`FUNCTIONS`,
  ``math.*``, ``python.*``, ``xacro.*``) and of methods of the plain types
  (:data:`METHODS`): ``f(x)``, ``math.sqrt(x)``, ``'a'.upper()``. Since no callable is ever
  a value, none can be passed as an argument, returned, subscripted out of a dict or
  reached through an attribute; ``map(float, xs)`` and ``filter(None, xs)`` take their
  function as a literal name from the same table. Attributes other than those are only dict
  keys (``yaml.key``, as xacro's ``dotify``).
- **Every result is bounded** before or as it is built (:class:`Limits`): a string's length,
  a container's logical size (shared sub-lists counted each time they appear, so an alias
  bomb is measured as what it would print), an integer's bits; the arguments of the calls
  that could build something big in one step (``ljust``, ``'%0999d' %``, ``range``,
  ``factorial``, ``comb`` ...) are checked first.
- **Total work and time are bounded** (:class:`Budget`): every node evaluated and every value
  built costs steps; a budget shared by a whole description ends in a clear error, as does
  its deadline. Expressions longer than :attr:`Limits.max_expression` characters or nested
  deeper than :attr:`Limits.max_depth` are refused before they are evaluated.

Errors are :class:`UnsafeExpression` (outside the subset, or a limit) with a message that
names the construct, or the usual ``TypeError`` / ``ValueError`` / ``ZeroDivisionError`` of
plain arithmetic on plain data.
"""

from __future__ import annotations

import ast
import math
import operator
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


class UnsafeExpression(Exception):
    """An expression outside the safe subset, or over a limit; the message names it."""


@dataclass(frozen=True)
class Limits:
    """Bounds on what one description may compute.

    Attributes:
        max_string: characters in one string.
        max_items: logical size of one value (every scalar and container counted, a shared
            sub-list once per appearance).
        max_int_bits: bits of one integer.
        max_steps: work units of a whole description (nodes evaluated plus values built).
        max_seconds: wall time of a whole description [s].
        max_expression: characters of one expression's text.
        max_depth: nesting of one expression's syntax tree, and of a value.
    """

    max_string: int = 1_000_000
    max_items: int = 1_000_000
    max_int_bits: int = 4096
    max_steps: int = 2_000_000
    max_seconds: float = 5.0
    max_expression: int = 10_000
    max_depth: int = 100

    @classmethod
    def from_environment(cls) -> Limits:
        """The defaults, with ``KINCAL_XACRO_STEPS`` / ``KINCAL_XACRO_SECONDS`` lifting the
        work and time budgets deliberately (a description that truly needs more)."""
        kw: dict = {}
        for var, key, kind in (("KINCAL_XACRO_STEPS", "max_steps", int),
                               ("KINCAL_XACRO_SECONDS", "max_seconds", float)):
            text = os.environ.get(var)
            if text:
                try:
                    kw[key] = kind(text)
                except ValueError:
                    raise UnsafeExpression(f"{var}={text!r} is not a number") from None
        return cls(**kw)


class Budget:
    """Work and time a description may spend; shared by all its expressions."""

    def __init__(self, limits: Limits | None = None):
        self.limits = limits or Limits.from_environment()
        self.steps = 0
        self.deadline = time.monotonic() + self.limits.max_seconds
        self._next_clock = 4096

    def charge(self, n: int = 1) -> None:
        self.steps += n
        if self.steps > self.limits.max_steps:
            raise UnsafeExpression(
                f"the description's work budget of {self.limits.max_steps} steps is spent "
                "(set KINCAL_XACRO_STEPS to lift it deliberately)")
        if self.steps >= self._next_clock:
            self._next_clock = self.steps + 4096
            if time.monotonic() > self.deadline:
                raise UnsafeExpression(
                    f"the description's time budget of {self.limits.max_seconds:g} s is spent "
                    "(set KINCAL_XACRO_SECONDS to lift it deliberately)")


_SCALARS = (bool, int, float, str, type(None))
_CONTAINERS = (list, tuple, dict, set)


def _short(text: str, n: int = 80) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 3] + "..."


class _Sizes:
    """Logical sizes of plain values, memoized per container (values are never mutated;
    the memo keeps them alive so an id is never reused)."""

    def __init__(self, limits: Limits, budget: Budget):
        self.limits = limits
        self.budget = budget
        self.memo: dict[int, tuple[Any, int]] = {}

    def of(self, v, depth: int = 0) -> int:
        t = type(v)
        if t is str:
            if len(v) > self.limits.max_string:
                raise UnsafeExpression(f"a string of {len(v)} characters is too large "
                                       f"(limit {self.limits.max_string})")
            return 1 + len(v) // 16
        if t is int:
            if v.bit_length() > self.limits.max_int_bits:
                raise UnsafeExpression(f"an integer of {v.bit_length()} bits is too large "
                                       f"(limit {self.limits.max_int_bits})")
            return 1 + v.bit_length() // 64
        if t in (bool, float) or v is None:
            return 1
        if t not in _CONTAINERS:
            raise UnsafeExpression(f"a {t.__name__} is not plain data (numbers, strings, "
                                   "booleans, None, lists, tuples, dicts, sets)")
        hit = self.memo.get(id(v))
        if hit is not None:
            return hit[1]
        if depth >= self.limits.max_depth:
            raise UnsafeExpression(f"a value nested deeper than {self.limits.max_depth} levels")
        items = v.items() if t is dict else v
        total = 1
        for item in items:
            if t is dict:
                total += self.of(item[0], depth + 1) + self.of(item[1], depth + 1)
            else:
                total += self.of(item, depth + 1)
            if total > self.limits.max_items:
                raise UnsafeExpression(f"a value of more than {self.limits.max_items} items "
                                       "is too large")
        self.budget.charge(len(v))
        self.memo[id(v)] = (v, total)
        return total

    def check(self, v):
        self.of(v)
        return v


# --------------------------------------------------------------------------- functions
# Each entry takes the interpreter (for its limits) and plain arguments. Functions that could
# build something big in one step check their arguments first; every result is measured by
# the interpreter after the call.

def _need_int(x, what: str) -> int:
    if type(x) is not int and type(x) is not bool:
        raise TypeError(f"{what} must be an integer, got {type(x).__name__}")
    return int(x)


def _range(ip, *args):
    for a in args:
        _need_int(a, "range()'s arguments")
    r = range(*args)
    if len(r) > ip.limits.max_items:
        raise UnsafeExpression(f"range of {len(r)} items is too large")
    return list(r)


def _round(ip, x, ndigits=None):
    if ndigits is not None and abs(_need_int(ndigits, "round()'s ndigits")) > 400:
        raise UnsafeExpression(f"round() to {ndigits} digits is not allowed")
    return round(x) if ndigits is None else round(x, ndigits)


def _sum(ip, items, start=0):
    total = start
    for v in items:
        total = ip.binop(ast.Add(), total, v)
    return total


def _str(ip, x=""):
    ip.sizes.of(x)
    return str(x)


def _repr(ip, x):
    ip.sizes.of(x)
    return repr(x)


def _factorial(ip, n):
    n = _need_int(n, "factorial()'s argument")
    if n > 400:  # 400! has 2886 bits; 500! beyond the integer limit
        raise UnsafeExpression(f"factorial({n}) is too large")
    return math.factorial(n)


def _comb_perm(fn):
    def call(ip, n, k=None):
        n = _need_int(n, f"{fn.__name__}()'s n")
        if n > ip.limits.max_int_bits:  # comb(n, k) <= 2 ** n; perm(n, k) <= n ** k
            raise UnsafeExpression(f"{fn.__name__}({n}, ...) is too large")
        return fn(n) if k is None else fn(n, k)
    return call


def _prod(ip, items, start=1):
    total = start
    for v in items:
        total = ip.binop(ast.Mult(), total, v)
    return total


def _lcm(ip, *ints):
    out = 1
    for v in ints:
        out = ip.sizes.check(math.lcm(out, v))
    return out


def _sorted(ip, items, reverse=False):
    return sorted(items, reverse=bool(reverse))


def _minmax(fn):
    def call(ip, *args, **kw):
        if set(kw) - {"default"}:
            raise UnsafeExpression(f"{fn.__name__}() takes no {', '.join(sorted(kw))} here")
        return fn(*args, **kw)
    return call


def _plain1(fn):
    """A builtin whose result is no larger than its arguments."""
    def call(ip, *args, **kw):
        return fn(*args, **kw)
    call.__name__ = fn.__name__
    return call


def _listing(fn):
    """A builtin returning an iterator: its items as a list."""
    def call(ip, *args, **kw):
        return list(fn(*args, **kw))
    call.__name__ = fn.__name__
    return call


def _tokenize(ip, s, sep=",; ", skip_empty=True):
    if type(s) is not str or type(sep) is not str:
        raise TypeError("tokenize() takes strings")
    parts = re.split("[" + re.escape(sep) + "]", s)
    return [p for p in parts if p] if skip_empty else parts


def _dotify(ip, d=None):
    if d is None:
        return {}
    if type(d) is not dict:
        raise TypeError(f"dotify() takes a dict, got {type(d).__name__}")
    return d


def _fatal(ip, *args):
    raise UnsafeExpression("xacro.fatal: " + " ".join(_short(str(a), 200) for a in args))


def _quiet(ip, *args, **kw):
    return ""


_MATH_SPECIAL = {
    "factorial": _factorial, "comb": _comb_perm(math.comb), "perm": _comb_perm(math.perm),
    "prod": _prod, "lcm": _lcm,
}
MATH_CONSTANTS = {k: v for k, v in vars(math).items()
                  if not k.startswith("_") and type(v) is float}
MATH_FUNCTIONS: dict[str, Callable] = {
    k: _MATH_SPECIAL.get(k, _plain1(v)) for k, v in vars(math).items()
    if not k.startswith("_") and callable(v)
}

#: the builtins xacro offers (directly and as ``python.*``), as plain-data functions;
#: ``type``, ``vars``, ``isinstance``, ``issubclass``, ``slice``, ``complex``, ``frozenset``
#: and ``hash`` are left out: each needs or returns something that is not plain data
PYTHON_FUNCTIONS: dict[str, Callable] = {
    "list": _plain1(list), "dict": _plain1(dict), "tuple": _plain1(tuple), "set": _plain1(set),
    "len": _plain1(len), "str": _str, "repr": _repr, "float": _plain1(float),
    "int": _plain1(int), "bool": _plain1(bool), "abs": _plain1(abs), "ord": _plain1(ord),
    "min": _minmax(min), "max": _minmax(max), "round": _round, "sum": _sum,
    "all": _plain1(all), "any": _plain1(any), "divmod": _plain1(divmod),
    "sorted": _sorted, "range": _range, "enumerate": _listing(enumerate),
    "reversed": _listing(reversed), "zip": _listing(zip),
    # map and filter take their function by literal name: see _Interpreter.call
}
PYTHON_CONSTANTS = {"True": True, "False": False, "None": None}


def _xacro_functions(arg: Callable, load_yaml: Callable | None, abs_filename: Callable | None):
    out = {"arg": lambda ip, name: arg(name), "dotify": _dotify, "tokenize": _tokenize,
           "fatal": _fatal, "message": _quiet, "warning": _quiet, "error": _quiet,
           "print_location": _quiet}
    if load_yaml is not None:
        out["load_yaml"] = lambda ip, filename: load_yaml(filename)
    if abs_filename is not None:
        out["abs_filename"] = lambda ip, spec: abs_filename(spec)
    return out


# --------------------------------------------------------------------------- methods
def _width(ip, w, what):
    w = _need_int(w, what)
    if w > ip.limits.max_string:
        raise UnsafeExpression(f"{what} {w} is too large (limit {ip.limits.max_string})")
    return w


def _pad(name):
    def call(ip, s, width, *rest):
        _width(ip, width, f"str.{name}() width")
        return getattr(str, name)(s, width, *rest)
    return call


def _replace(ip, s, old, new, count=-1):
    if type(old) is not str or type(new) is not str:
        raise TypeError("str.replace() takes strings")
    n = s.count(old) if count < 0 else min(count, s.count(old))
    if len(s) + n * len(new) > ip.limits.max_string:
        raise UnsafeExpression("str.replace() result is too large")
    return s.replace(old, new, count)


def _join(ip, sep, items):
    items = list(items)
    if not all(type(i) is str for i in items):
        raise TypeError("str.join() takes strings")
    if sum(map(len, items)) + len(sep) * max(len(items) - 1, 0) > ip.limits.max_string:
        raise UnsafeExpression("str.join() result is too large")
    return sep.join(items)


def _expandtabs(ip, s, tabsize=8):
    _width(ip, _need_int(tabsize, "tabsize") * (s.count("\t") + 1), "str.expandtabs() result")
    return s.expandtabs(tabsize)


def _method(cls, name):
    fn = getattr(cls, name)

    def call(ip, obj, *args, **kw):
        return fn(obj, *args, **kw)
    return call


_STR_PLAIN = ("capitalize", "casefold", "count", "endswith", "find", "index", "isalnum",
              "isalpha", "isascii", "isdecimal", "isdigit", "isidentifier", "islower",
              "isnumeric", "isspace", "istitle", "isupper", "lower", "lstrip", "partition",
              "removeprefix", "removesuffix", "rfind", "rindex", "rpartition", "rsplit",
              "rstrip", "split", "splitlines", "startswith", "strip", "swapcase", "title",
              "upper")
#: methods callable on plain values, by type; none returns a callable or a non-plain value
METHODS: dict[type, dict[str, Callable]] = {
    str: {**{m: _method(str, m) for m in _STR_PLAIN},
          "ljust": _pad("ljust"), "rjust": _pad("rjust"), "center": _pad("center"),
          "zfill": _pad("zfill"), "replace": _replace, "join": _join,
          "expandtabs": _expandtabs},
    list: {"count": _method(list, "count"), "index": _method(list, "index")},
    tuple: {"count": _method(tuple, "count"), "index": _method(tuple, "index")},
    dict: {"get": _method(dict, "get"),
           "keys": lambda ip, d: list(d.keys()), "values": lambda ip, d: list(d.values()),
           "items": lambda ip, d: [tuple(kv) for kv in d.items()]},
    set: {},
}

# printf-style conversions: flags, width, precision, conversion; '*' and big widths refused
_PERCENT = re.compile(r"%(?:\([^)]*\))?[-#0 +]*(\*|\d+)?(?:\.(\*|\d+))?[hlL]?(.)", re.DOTALL)
_FORMAT_SPEC = re.compile(r"^(?:.?[<>=^])?[-+ ]?#?0?(\d{0,3})[,_]?(?:\.(\d{1,3}))?"
                          r"[bcdeEfFgGnosxX%]?$")


# --------------------------------------------------------------------------- interpreter
_CMPOPS = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
           ast.Gt: operator.gt, ast.GtE: operator.ge, ast.In: lambda a, b: a in b,
           ast.NotIn: lambda a, b: a not in b, ast.Is: operator.is_, ast.IsNot: operator.is_not}
_UNOPS = {ast.UAdd: operator.pos, ast.USub: operator.neg, ast.Not: operator.not_,
          ast.Invert: operator.invert}
_ARITH = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
          ast.Div: operator.truediv, ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod,
          ast.Pow: operator.pow, ast.LShift: operator.lshift, ast.RShift: operator.rshift,
          ast.BitAnd: operator.and_, ast.BitOr: operator.or_, ast.BitXor: operator.xor}
_SEQUENCES = (str, list, tuple)


class Scope:
    """What names mean in one expression.

    Attributes:
        lookup: name -> value (xacro's properties and arguments); raises KeyError when
            unknown. Values that are not plain data are refused when used.
        functions: names callable directly (``len``, ``sin``, ``arg`` ...).
        namespaces: ``math`` / ``python`` / ``xacro`` -> their functions.
        constants: names with a fixed value when ``lookup`` lacks them (``pi``, ``true``).
    """

    def __init__(self, lookup: Callable[[str], Any], functions: dict, namespaces: dict,
                 constants: dict):
        self.lookup, self.functions = lookup, functions
        self.namespaces, self.constants = namespaces, constants


def default_scope(lookup: Callable[[str], Any] | None = None, *, arg: Callable | None = None,
                  load_yaml: Callable | None = None, abs_filename: Callable | None = None,
                  extra_functions: dict | None = None) -> Scope:
    """xacro's names: ``math.*`` and ``python.*`` (and both directly, as xacro offers them),
    ``xacro.*``; ``lookup`` resolves properties and arguments first."""
    def no_names(n):
        raise KeyError(n)

    def no_args(name):
        raise UnsafeExpression(f"xacro.arg({name!r}): no arguments here")
    xacro_ns = _xacro_functions(arg or no_args, load_yaml, abs_filename)
    functions = {**MATH_FUNCTIONS, **PYTHON_FUNCTIONS}
    for k in ("load_yaml", "abs_filename", "dotify"):  # xacro's deprecated direct names
        if k in xacro_ns:
            functions[k] = xacro_ns[k]
    functions.update(extra_functions or {})
    return Scope(lookup or no_names, functions,
                 {"math": MATH_FUNCTIONS, "python": PYTHON_FUNCTIONS, "xacro": xacro_ns},
                 {**MATH_CONSTANTS, **PYTHON_CONSTANTS, "true": True, "false": False})


class _Interpreter:
    def __init__(self, scope: Scope, budget: Budget):
        self.scope = scope
        self.budget = budget
        self.limits = budget.limits
        self.sizes = _Sizes(self.limits, budget)
        self.locals: list[dict] = []

    # ---------------------------------------------------------------- names
    def _local(self, n: str):
        for frame in reversed(self.locals):
            if n in frame:
                return True, frame[n]
        return False, None

    def _bound(self, n: str):
        """(True, value) for a name bound to data: a comprehension variable or a property."""
        found, v = self._local(n)
        if found:
            return True, v
        try:
            v = self.scope.lookup(n)
        except KeyError:
            return False, None
        if type(v) in _SCALARS or type(v) in _CONTAINERS:
            return True, v
        return False, v  # a function, namespace or block: not a value

    def name(self, n: str):
        found, v = self._bound(n)
        if found:
            self.sizes.of(v)
            return v
        if n in self.scope.constants:
            return self.scope.constants[n]
        if n in self.scope.functions:
            raise UnsafeExpression(f"{n!r} is a function: call it by name, e.g. {n}(...)")
        if n in self.scope.namespaces:
            raise UnsafeExpression(f"{n!r} is a namespace: use {n}.<name>")
        if v is not None:
            raise UnsafeExpression(f"name {n!r} is not plain data ({type(v).__name__})")
        raise NameError(f"name {n!r} is not defined")

    def _function(self, node) -> tuple[str, Callable | None]:
        """The function a call names literally: ``f`` or ``ns.f`` (None: ``map``, ``filter``)."""
        if type(node) is ast.Name:
            n = node.id
            if self._bound(n)[0]:
                raise UnsafeExpression(f"{n!r} is data, not a function")
            if n in ("map", "filter"):
                return n, None
            if n in self.scope.functions:
                return n, self.scope.functions[n]
            raise UnsafeExpression(f"{n}() is not an allowed function")
        if (type(node) is ast.Attribute and type(node.value) is ast.Name
                and node.value.id in self.scope.namespaces and not self._bound(node.value.id)[0]):
            ns, f = node.value.id, node.attr
            if ns == "python" and f in ("map", "filter"):
                return f, None
            table = self.scope.namespaces[ns]
            if f in table:
                return f"{ns}.{f}", table[f]
            raise UnsafeExpression(f"{ns}.{f}() is not an allowed function")
        raise UnsafeExpression("only functions named literally (f(...), math.f(...), "
                               "value.method(...)) may be called")

    # ---------------------------------------------------------------- evaluation
    def ev(self, node):  # noqa: C901 - one branch per node type reads best
        self.budget.charge()
        t = type(node)
        if t is ast.Expression:
            return self.ev(node.body)
        if t is ast.Constant:
            if type(node.value) not in _SCALARS:
                raise UnsafeExpression(f"a {type(node.value).__name__} literal is not allowed")
            return self.sizes.check(node.value)
        if t is ast.Name:
            return self.name(node.id)
        if t is ast.BinOp:
            return self.binop(node.op, self.ev(node.left), self.ev(node.right))
        if t is ast.UnaryOp:
            v = self.ev(node.operand)
            if type(node.op) is ast.Invert and type(v) is not int:
                raise TypeError(f"~ takes an integer, got {type(v).__name__}")
            return self.sizes.check(_UNOPS[type(node.op)](v))
        if t is ast.BoolOp:
            is_and = type(node.op) is ast.And
            val = None
            for v in node.values:
                val = self.ev(v)
                if bool(val) != is_and:
                    return val
            return val
        if t is ast.Compare:
            left = self.ev(node.left)
            for op, comp in zip(node.ops, node.comparators, strict=True):
                right = self.ev(comp)
                if not _CMPOPS[type(op)](left, right):
                    return False
                left = right
            return True
        if t is ast.IfExp:
            return self.ev(node.body) if self.ev(node.test) else self.ev(node.orelse)
        if t is ast.Attribute:
            return self.attribute(node)
        if t is ast.Subscript:
            obj = self.ev(node.value)
            if type(obj) not in (*_SEQUENCES, dict):
                raise TypeError(f"a {type(obj).__name__} cannot be indexed")
            key = (self.ev(node.slice) if type(node.slice) is not ast.Slice else
                   self.slice(node.slice))
            return obj[key]
        if t in (ast.Tuple, ast.List, ast.Set):
            items = self._items(node.elts)
            return self.sizes.check({ast.Tuple: tuple, ast.List: list, ast.Set: set}[t](items))
        if t is ast.Dict:
            out = {}
            for k, v in zip(node.keys, node.values, strict=True):
                if k is None:
                    d = self.ev(v)
                    if type(d) is not dict:
                        raise TypeError("** needs a dict")
                    out.update(d)
                else:
                    out[self.ev(k)] = self.ev(v)
                self._cap(len(out))
            return self.sizes.check(out)
        if t in (ast.ListComp, ast.SetComp, ast.GeneratorExp, ast.DictComp):
            return self.comprehension(node)
        if t is ast.JoinedStr:
            parts = [self.ev(v) for v in node.values]
            return self.sizes.check(self._join_checked(parts))
        if t is ast.FormattedValue:
            return self.formatted(node)
        if t is ast.Call:
            return self.call(node)
        raise UnsafeExpression(f"{t.__name__} is not allowed in an expression")

    def _cap(self, n: int):
        if n > self.limits.max_items:
            raise UnsafeExpression(f"more than {self.limits.max_items} items")

    @staticmethod
    def _iterable(v):
        if type(v) not in (*_SEQUENCES, dict, set):
            raise TypeError(f"a {type(v).__name__} is not iterable")
        return v

    def _join_checked(self, parts):
        if sum(len(p) for p in parts) > self.limits.max_string:
            raise UnsafeExpression("string too large")
        return "".join(parts)

    def slice(self, node):
        vals = [None if v is None else self.ev(v) for v in (node.lower, node.upper, node.step)]
        for v in vals:
            if v is not None and type(v) not in (int, bool):
                raise TypeError("slice bounds must be integers")
        return slice(*vals)

    def attribute(self, node):
        if (type(node.value) is ast.Name and node.value.id in self.scope.namespaces
                and not self._bound(node.value.id)[0]):
            ns = node.value.id
            consts = {"math": MATH_CONSTANTS, "python": PYTHON_CONSTANTS}.get(ns, {})
            if node.attr in consts:
                return consts[node.attr]
            raise UnsafeExpression(f"{ns}.{node.attr} is a function or not allowed: call it "
                                   f"by name, e.g. {ns}.{node.attr}(...)")
        obj = self.ev(node.value)
        if type(obj) is dict:
            if node.attr in obj:
                return obj[node.attr]  # xacro's dotify: yaml.key
            raise UnsafeExpression(f"the dict has no key {_short(node.attr)!r}")
        raise UnsafeExpression(f"attribute {_short(node.attr)!r} of a {type(obj).__name__} is "
                               "not allowed (only dict keys, and methods when called)")

    def formatted(self, node):
        v = self.ev(node.value)
        if node.conversion == 114:
            v = _repr(self, v)
        elif node.conversion == 97:
            self.sizes.of(v)
            v = ascii(v)
        if node.format_spec is None:
            return _str(self, v)
        spec = self.ev(node.format_spec)
        m = _FORMAT_SPEC.match(spec)
        if m is None or type(v) not in (int, float, str, bool):
            raise UnsafeExpression(f"format specification {_short(spec)!r} is not allowed")
        return format(v, spec)

    def binop(self, op, a, b):
        t = type(op)
        if t not in _ARITH:
            raise UnsafeExpression(f"operator {t.__name__} is not allowed")
        bits = self.limits.max_int_bits
        ta, tb = type(a), type(b)
        if t is ast.Mult:
            for seq, n in ((a, b), (b, a)):
                if type(seq) in _SEQUENCES and type(n) in (int, bool):
                    if len(seq) * max(n, 0) > self.limits.max_items and len(seq) * n > 0:
                        raise UnsafeExpression(f"a sequence of {len(seq) * n} items is too large")
            if ta is int and tb is int and a.bit_length() + b.bit_length() > bits:
                raise UnsafeExpression("an integer product too large")
        elif t is ast.Add:
            if ta in _SEQUENCES and tb is ta and len(a) + len(b) > self.limits.max_items:
                raise UnsafeExpression(f"a sequence of {len(a) + len(b)} items is too large")
        elif t is ast.Pow:
            if ta in (int, bool) and tb in (int, bool) and b > 0 and abs(a) > 1:
                if b * abs(a).bit_length() > bits:
                    raise UnsafeExpression(f"{_short(repr(a))} ** {b} is too large")
        elif t is ast.LShift:
            if tb in (int, bool) and ta in (int, bool) and a and b + a.bit_length() > bits:
                raise UnsafeExpression(f"<< {b} is too large")
        elif t is ast.Mod and ta is str:
            self._check_percent(a, b)
        try:
            out = _ARITH[t](a, b)
        except OverflowError as exc:
            raise ArithmeticError(f"overflow: {exc}") from None
        self.budget.charge(1 + (len(out) // 64 if type(out) in _SEQUENCES else 0))
        return self.sizes.check(out)

    def _check_percent(self, fmt: str, args):
        for m in _PERCENT.finditer(fmt):
            width, prec = m.group(1), m.group(2)
            for v in (width, prec):
                if v == "*" or (v is not None and int(v) > 1000):
                    raise UnsafeExpression(f"'%' format width or precision {v} is not allowed")
        for v in (args if type(args) is tuple else (args,)):
            self.sizes.of(v)

    def call(self, node):
        f = node.func
        if type(f) is ast.Attribute and not (
                type(f.value) is ast.Name and f.value.id in self.scope.namespaces
                and not self._bound(f.value.id)[0]):
            obj = self.ev(f.value)
            table = METHODS.get(type(obj), {})
            if f.attr not in table:
                raise UnsafeExpression(f"method {_short(f.attr)!r} of a {type(obj).__name__} is "
                                       "not allowed")
            args, kwargs = self._arguments(node)
            return self.sizes.check(table[f.attr](self, obj, *args, **kwargs))
        name, fn = self._function(f)
        if fn is None:  # map / filter: the function by literal name
            if (len(node.args) != 2 or node.keywords
                    or any(type(a) is ast.Starred for a in node.args)):
                raise UnsafeExpression(f"{name}() takes a function name and an iterable")
            items = self._iterable(self.ev(node.args[1]))
            if (name == "filter" and type(node.args[0]) is ast.Constant
                    and node.args[0].value is None):
                return self.sizes.check([v for v in items if v])
            fname, g = self._function(node.args[0])
            if g is None:
                raise UnsafeExpression(f"{name}() of {fname} is not allowed")
            out = []
            for v in items:
                self.budget.charge()
                r = self.sizes.check(g(self, v))
                if name == "map":
                    out.append(r)
                elif r:
                    out.append(v)
            return self.sizes.check(out)
        args, kwargs = self._arguments(node)
        return self.sizes.check(fn(self, *args, **kwargs))

    def _items(self, nodes) -> list:
        """The values of a display's elements or a call's arguments, ``*x`` expanded."""
        items: list = []
        for e in nodes:
            if type(e) is ast.Starred:
                items.extend(self._iterable(self.ev(e.value)))
            else:
                items.append(self.ev(e))
            self._cap(len(items))
        return items

    def _arguments(self, node):
        args = self._items(node.args)
        kwargs = {}
        for kw in node.keywords:
            if kw.arg is None:
                d = self.ev(kw.value)
                if type(d) is not dict or not all(type(k) is str for k in d):
                    raise TypeError("** needs a dict with string keys")
                kwargs.update(d)
            else:
                kwargs[kw.arg] = self.ev(kw.value)
        return args, kwargs

    def comprehension(self, node) -> Any:
        results: list = []

        def loop(gens):
            if not gens:
                if type(node) is ast.DictComp:
                    results.append((self.ev(node.key), self.ev(node.value)))
                else:
                    results.append(self.ev(node.elt))
                self._cap(len(results))
                return
            g = gens[0]
            if g.is_async:
                raise UnsafeExpression("async comprehensions are not allowed")
            for item in self._iterable(self.ev(g.iter)):
                self.locals.append({})
                try:
                    self.bind(g.target, item)
                    if all(self.ev(c) for c in g.ifs):
                        loop(gens[1:])
                finally:
                    self.locals.pop()

        loop(node.generators)
        if type(node) is ast.DictComp:
            return self.sizes.check(dict(results))
        return self.sizes.check(set(results) if type(node) is ast.SetComp else results)

    def bind(self, target, value):
        if type(target) is ast.Name:
            self.locals[-1][target.id] = value
        elif type(target) in (ast.Tuple, ast.List):
            vals = list(self._iterable(value))
            if len(vals) != len(target.elts):
                raise UnsafeExpression("cannot unpack")
            for t, v in zip(target.elts, vals, strict=True):
                self.bind(t, v)
        else:
            raise UnsafeExpression(f"{type(target).__name__} is not allowed as a loop target")


def _depth(tree, limit: int) -> None:
    stack = [(tree, 0)]
    while stack:
        node, d = stack.pop()
        if d > limit:
            raise UnsafeExpression(f"expression nested deeper than {limit} levels")
        stack.extend((c, d + 1) for c in ast.iter_child_nodes(node))


def parse(expr: str, limits: Limits) -> ast.Expression:
    """The syntax tree of ``expr``, refused when too long or too deep."""
    text = expr.strip()
    if len(text) > limits.max_expression:
        raise UnsafeExpression(f"an expression of {len(text)} characters is too long "
                               f"(limit {limits.max_expression}): {_short(text, 60)!r}")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise UnsafeExpression(f"invalid expression {_short(text)!r}: {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise UnsafeExpression(f"expression {_short(text)!r} is nested too deeply") from None
    _depth(tree, limits.max_depth)
    return tree


def evaluate(expr: str, lookup: Callable[[str], Any] | None = None, *,
             scope: Scope | None = None, budget: Budget | None = None):
    """Evaluate ``expr`` in the safe subset; the result is plain data.

    Args:
        expr: the expression's text.
        lookup: name -> value for properties and arguments (KeyError when unknown); used with
            :func:`default_scope` when ``scope`` is not given.
        scope: the names, functions and namespaces the expression may use.
        budget: work and time shared with other expressions (a fresh one by default).
    Raises:
        UnsafeExpression: naming the construct outside the subset, or the limit reached.
    """
    budget = budget or Budget()
    tree = parse(expr, budget.limits)
    return _Interpreter(scope or default_scope(lookup), budget).ev(tree)


def measure(value, budget: Budget | None = None) -> int:
    """The logical size of a plain value (see :class:`Limits`); raises UnsafeExpression for
    anything that is not plain data or is over a limit."""
    budget = budget or Budget()
    return _Sizes(budget.limits, budget).of(value)


__all__ = ["Budget", "Limits", "Scope", "UnsafeExpression", "default_scope", "evaluate",
           "measure", "parse"]
