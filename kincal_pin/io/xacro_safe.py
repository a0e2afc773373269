"""Xacro without code execution, and without reading outside the robot's folders.

xacro evaluates ``${...}`` and ``$(eval ...)`` with Python's ``eval``; ``$(eval)`` even with
the full builtins, so a description can run any command as the user who loads it. Here both
go through :func:`evaluate`, a small interpreter of a safe subset of Python expressions:

- literals, names of xacro properties and arguments, arithmetic, comparisons, boolean logic,
  ``a if c else b``, indexing and slicing, list / tuple / dict / set displays and
  comprehensions;
- calls of the functions xacro offers (``math.*``, ``xacro.arg``, ``xacro.load_yaml``,
  ``xacro.dotify``, ``len``, ``min``, ``float`` …) and of methods of str, list and dict;
- attribute access only to names that do not start with ``_`` and are not a way out
  (``format``, ``mro``, frame and code attributes).

``type``, ``vars``, ``exec``, ``eval``, ``open``, ``__import__``, lambdas and every dunder are
refused with an error naming the expression; ``**`` and ``*`` refuse results too big to
build. ``xacro:include`` and ``xacro.load_yaml`` read only inside the robot's folders
(:class:`kincal_pin.io.paths.ResourceRoots`). There is no switch to turn this off: a
description that needs more than arithmetic is not a description.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import operator
from pathlib import Path
from typing import Any, Callable, Iterator

from .paths import ResourceRoots

#: builtins never reachable, under whatever name a namespace offers them
FORBIDDEN_NAMES = frozenset({
    "type", "vars", "eval", "exec", "compile", "open", "input", "getattr", "setattr",
    "delattr", "globals", "locals", "dir", "help", "breakpoint", "memoryview", "object",
    "super", "classmethod", "staticmethod", "property", "exit", "quit", "print", "__import__",
})
_FORBIDDEN_OBJECTS = {id(getattr(builtins, n)) for n in FORBIDDEN_NAMES if hasattr(builtins, n)}
FORBIDDEN_ATTRS = FORBIDDEN_NAMES | {
    "format", "format_map", "mro", "gi_frame", "gi_code", "cr_frame", "cr_code", "ag_frame",
    "ag_code", "f_globals", "f_locals", "f_builtins", "f_back", "tb_frame", "func_globals",
}


def _checked(value, what: str):
    if id(value) in _FORBIDDEN_OBJECTS:
        raise UnsafeExpression(f"{what} is a builtin that is not allowed")
    return value
MAX_INT_BITS = 4096        # ``2 ** 5000`` and beyond are refused
MAX_SEQUENCE = 1_000_000   # ``'a' * 10 ** 9`` is refused


class UnsafeExpression(Exception):
    """An expression outside the safe subset; the message names the construct."""


def _pow(a, b):
    if isinstance(a, int) and isinstance(b, int) and not isinstance(a, bool):
        if b > 0 and abs(a) > 1 and b * max(abs(a).bit_length(), 1) > MAX_INT_BITS:
            raise UnsafeExpression(f"{a} ** {b} is too large")
    return operator.pow(a, b)


def _mul(a, b):
    for seq, n in ((a, b), (b, a)):
        if isinstance(seq, (str, bytes, list, tuple)) and isinstance(n, int):
            if len(seq) * n > MAX_SEQUENCE:
                raise UnsafeExpression(f"a sequence of {len(seq) * n} items is too large")
    if isinstance(a, int) and isinstance(b, int) and a.bit_length() + b.bit_length() > MAX_INT_BITS:
        raise UnsafeExpression("integer product too large")
    return operator.mul(a, b)


def _lshift(a, b):
    if isinstance(b, int) and b > MAX_INT_BITS:
        raise UnsafeExpression(f"<< {b} is too large")
    return operator.lshift(a, b)


_BINOPS: dict[type, Callable] = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: _mul, ast.Div: operator.truediv,
    ast.FloorDiv: operator.floordiv, ast.Mod: operator.mod, ast.Pow: _pow,
    ast.LShift: _lshift, ast.RShift: operator.rshift, ast.BitAnd: operator.and_,
    ast.BitOr: operator.or_, ast.BitXor: operator.xor,
}
_UNOPS = {ast.UAdd: operator.pos, ast.USub: operator.neg, ast.Not: operator.not_,
          ast.Invert: operator.invert}
_CMPOPS = {ast.Eq: operator.eq, ast.NotEq: operator.ne, ast.Lt: operator.lt, ast.LtE: operator.le,
           ast.Gt: operator.gt, ast.GtE: operator.ge, ast.In: lambda a, b: a in b,
           ast.NotIn: lambda a, b: a not in b, ast.Is: operator.is_, ast.IsNot: operator.is_not}


class _Interpreter:
    def __init__(self, lookup: Callable[[str], Any], replace: dict):
        self.lookup = lookup
        self.replace = replace  # function object -> its confined stand-in
        self.scopes: list[dict] = []

    def name(self, n: str):
        if n.startswith("__"):
            raise UnsafeExpression(f"name {n!r} is not allowed")
        for scope in reversed(self.scopes):
            if n in scope:
                return scope[n]
        return _checked(self.lookup(n), f"name {n!r}")

    def ev(self, node):  # noqa: C901 - one branch per node type reads best
        t = type(node)
        if t is ast.Expression:
            return self.ev(node.body)
        if t is ast.Constant:
            return node.value
        if t is ast.Name:
            return self.name(node.id)
        if t is ast.BinOp:
            op = _BINOPS.get(type(node.op))
            if op is None:
                raise UnsafeExpression(f"operator {type(node.op).__name__} is not allowed")
            return op(self.ev(node.left), self.ev(node.right))
        if t is ast.UnaryOp:
            return _UNOPS[type(node.op)](self.ev(node.operand))
        if t is ast.BoolOp:
            is_and = isinstance(node.op, ast.And)
            val = None
            for v in node.values:
                val = self.ev(v)
                if bool(val) != is_and:
                    return val
            return val
        if t is ast.Compare:
            left = self.ev(node.left)
            for op, comp in zip(node.ops, node.comparators):
                right = self.ev(comp)
                if not _CMPOPS[type(op)](left, right):
                    return False
                left = right
            return True
        if t is ast.IfExp:
            return self.ev(node.body) if self.ev(node.test) else self.ev(node.orelse)
        if t is ast.Attribute:
            if node.attr.startswith("_") or node.attr in FORBIDDEN_ATTRS:
                raise UnsafeExpression(f"attribute {node.attr!r} is not allowed")
            obj = self.ev(node.value)
            if isinstance(obj, dict) and node.attr in obj and not hasattr(dict, node.attr):
                return _checked(obj[node.attr], f"attribute {node.attr!r}")  # xacro namespaces
            return _checked(getattr(obj, node.attr), f"attribute {node.attr!r}")
        if t is ast.Subscript:
            return self.ev(node.value)[self.ev(node.slice)]
        if t is ast.Slice:
            return slice(*(None if v is None else self.ev(v) for v in (node.lower, node.upper, node.step)))
        if t in (ast.Tuple, ast.List, ast.Set):
            items = []
            for e in node.elts:
                if isinstance(e, ast.Starred):
                    items.extend(self.ev(e.value))
                else:
                    items.append(self.ev(e))
            return {ast.Tuple: tuple, ast.List: list, ast.Set: set}[t](items)
        if t is ast.Dict:
            out = {}
            for k, v in zip(node.keys, node.values):
                if k is None:
                    out.update(self.ev(v))
                else:
                    out[self.ev(k)] = self.ev(v)
            return out
        if t in (ast.ListComp, ast.SetComp, ast.GeneratorExp, ast.DictComp):
            return self.comprehension(node)
        if t is ast.JoinedStr:
            return "".join(self.ev(v) for v in node.values)
        if t is ast.FormattedValue:
            if node.format_spec is not None:
                raise UnsafeExpression("format specifications are not allowed")
            v = self.ev(node.value)
            return {-1: str, 115: str, 114: repr, 97: ascii}[node.conversion](v)
        if t is ast.Call:
            fn = _checked(self.ev(node.func), "the function called")
            fn = self.replace.get(_key(fn), fn)
            args = []
            for a in node.args:
                if isinstance(a, ast.Starred):
                    args.extend(self.ev(a.value))
                else:
                    args.append(self.ev(a))
            kwargs = {}
            for kw in node.keywords:
                if kw.arg is None:
                    kwargs.update(self.ev(kw.value))
                else:
                    kwargs[kw.arg] = self.ev(kw.value)
            return fn(*args, **kwargs)
        raise UnsafeExpression(f"{t.__name__} is not allowed in an expression")

    def comprehension(self, node):
        results: list = []

        def loop(gens):
            if not gens:
                if isinstance(node, ast.DictComp):
                    results.append((self.ev(node.key), self.ev(node.value)))
                else:
                    results.append(self.ev(node.elt))
                if len(results) > MAX_SEQUENCE:
                    raise UnsafeExpression("comprehension too large")
                return
            g = gens[0]
            if g.is_async:
                raise UnsafeExpression("async comprehensions are not allowed")
            for item in self.ev(g.iter):
                self.scopes.append({})
                try:
                    self.bind(g.target, item)
                    if all(self.ev(c) for c in g.ifs):
                        loop(gens[1:])
                finally:
                    self.scopes.pop()

        loop(node.generators)
        if isinstance(node, ast.DictComp):
            return dict(results)
        return set(results) if isinstance(node, ast.SetComp) else list(results)

    def bind(self, target, value):
        if isinstance(target, ast.Name):
            if target.id.startswith("__"):
                raise UnsafeExpression(f"name {target.id!r} is not allowed")
            self.scopes[-1][target.id] = value
        elif isinstance(target, (ast.Tuple, ast.List)):
            vals = list(value)
            if len(vals) != len(target.elts):
                raise UnsafeExpression("cannot unpack")
            for t, v in zip(target.elts, vals):
                self.bind(t, v)
        else:
            raise UnsafeExpression(f"{type(target).__name__} is not allowed as a loop target")


def _key(fn):
    try:
        hash(fn)
        return fn
    except TypeError:
        return None


def evaluate(expr: str, lookup: Callable[[str], Any], replace: dict | None = None):
    """Evaluate ``expr`` in the safe subset; names resolve through ``lookup``.

    Raises:
        UnsafeExpression: naming the construct outside the subset.
    """
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError as exc:
        raise UnsafeExpression(f"invalid expression {expr.strip()!r}: {exc.msg}") from None
    return _Interpreter(lookup, replace or {}).ev(tree)


@contextlib.contextmanager
def safe_xacro(roots: ResourceRoots, find: Callable[[str], str]) -> Iterator[list[str]]:
    """Run ``xacro.process_file`` inside this: its evaluators are :func:`evaluate`, its
    includes and YAML reads are confined to ``roots``, ``$(find pkg)`` calls ``find``.

    Yields the list of files xacro read (the description's inputs), filled as it goes.
    """
    import xacro
    from xacro import substitution_args as sa

    read: list[str] = []

    def confined(path: str, what: str) -> str:
        p = Path(path)
        if not roots.allows(p):
            raise xacro.XacroException(f"{what} {path!r} is outside the robot's folders "
                                       f"({roots.describe()}); pass its folder as a package dir")
        read.append(str(p))
        return path

    def safe_eval(expr, globals, locals=None):
        table = globals if locals is None else locals

        def lookup(n):
            try:
                return table[n]
            except KeyError:
                raise NameError(f"name {n!r} is not defined") from None
        try:
            return evaluate(expr, lookup, replace)
        except UnsafeExpression as exc:
            raise xacro.XacroException(f"refused expression {expr.strip()!r}: {exc}") from None

    orig_load_yaml = xacro.load_yaml

    def load_yaml(filename):
        return orig_load_yaml(confined(xacro.abs_filename_spec(filename), "YAML file"))

    replace = {orig_load_yaml: load_yaml}
    ns = xacro._global_symbols.get("xacro")
    if ns is not None and "load_yaml" in ns:
        replace[ns["load_yaml"]] = load_yaml
    for k in ("load_yaml",):
        f = xacro._global_symbols.get(k)
        if f is not None:
            replace[f] = load_yaml

    def subst_eval(s, context):
        context.setdefault("arg", {})
        funcs = {"arg": lambda name: sa.convert_value(sa._eval_arg(name, args=context["arg"]), "auto"),
                 "dirname": lambda: sa._eval_dirname(context["filename"])}
        funcs.update({k: v for k, v in sa._eval_dict.items() if not k.startswith("_")})

        def lookup(n):
            if n in funcs:
                return funcs[n]
            if n in context["arg"]:
                return sa.convert_value(context["arg"][n], "auto")
            raise NameError(f"name {n!r} is not defined")
        try:
            return str(evaluate(s, lookup, replace))
        except UnsafeExpression as exc:
            raise sa.SubstitutionException(f"refused $(eval {s.strip()}): {exc}") from None

    orig_includes = xacro.get_include_files

    def get_include_files(spec, symbols):
        for f in orig_includes(spec, symbols):
            yield confined(f, "include")

    saved = (xacro.safe_eval, sa._eval, xacro.get_include_files, sa._eval_find,
             sa._eval_dict.get("find"), list(xacro.all_includes))
    xacro.safe_eval, sa._eval, xacro.get_include_files = safe_eval, subst_eval, get_include_files
    sa._eval_find = find
    sa._eval_dict["find"] = find
    try:
        yield read
    finally:
        (xacro.safe_eval, sa._eval, xacro.get_include_files, sa._eval_find, old_find,
         old_includes) = saved
        if old_find is not None:
            sa._eval_dict["find"] = old_find
        xacro.all_includes[:] = old_includes


__all__ = ["UnsafeExpression", "evaluate", "safe_xacro"]
