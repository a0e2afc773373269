"""Xacro without code execution, and without reading outside the robot's folders.

xacro evaluates ``${...}`` and ``$(eval ...)`` with Python's ``eval`` (``$(eval)`` even with
every builtin), so a description could run any command as the user who loads it. Inside
:func:`safe_xacro` both go through :func:`kincal_pin.io.safe_eval.evaluate` instead, whose
values are plain data only and whose calls name a fixed table of pure functions (see that
module: there is no way out to look for, since no function, method, type or namespace is ever
a value). One :class:`~kincal_pin.io.safe_eval.Budget` bounds the work and time of the whole
description: expressions, property look-ups and macro expansions all spend it.

Files: ``xacro:include`` (globs too) and ``xacro.load_yaml`` read only regular files inside
the robot's folders (:class:`kincal_pin.io.paths.ResourceRoots`); YAML is parsed by
:mod:`kincal_pin.io.safe_yaml`, never by PyYAML's global loaders. ``$(find pkg)`` resolves
among the same folders; ``$(env VAR)`` is refused and ``$(optenv VAR default)`` gives its
default, so no environment variable reaches a description. There is no switch to turn this
off: a description that needs more than arithmetic is not a description.
"""

from __future__ import annotations

import contextlib
import glob
import os
import re
import stat
from collections.abc import Callable, Iterator
from pathlib import Path

from .paths import ResourceRoots
from .safe_eval import Budget, Limits, UnsafeExpression, default_scope, evaluate
from .safe_yaml import YamlError, load_file

#: the largest file an include or load_yaml may read [bytes]
MAX_FILE_BYTES = 20_000_000
#: the most files one glob include may name
MAX_GLOB = 1000


def _short(text, n: int = 120) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 3] + "..."


@contextlib.contextmanager
def safe_xacro(roots: ResourceRoots, find: Callable[[str], str],
               limits: Limits | None = None) -> Iterator[list[str]]:
    """Run ``xacro.process_file`` inside this: its evaluators are :func:`evaluate`, its
    includes and YAML reads are confined to ``roots``, ``$(find pkg)`` calls ``find``.

    Yields the list of files xacro read (the description's inputs), filled as it goes.
    """
    import xacro
    from xacro import substitution_args as sa

    budget = Budget(limits)
    read: list[str] = []

    def confined(path: str, what: str) -> str:
        p = Path(path)
        if not roots.allows(p):
            raise xacro.XacroException(f"{what} {_short(path)!r} is outside the robot's folders "
                                       f"({roots.describe()}); pass its folder as a package dir")
        try:
            st = os.stat(p)
        except OSError as exc:
            raise xacro.XacroException(f"{what} {_short(path)!r}: {exc.strerror}") from None
        if not stat.S_ISREG(st.st_mode):
            raise xacro.XacroException(f"{what} {_short(path)!r} is not a regular file (a folder, "
                                       "pipe or device); refusing to read it")
        if st.st_size > MAX_FILE_BYTES:
            raise xacro.XacroException(f"{what} {_short(path)!r} has {st.st_size} bytes, more "
                                       f"than the {MAX_FILE_BYTES} a description may read")
        read.append(str(p))
        return str(path)

    def load_yaml(filename):
        if type(filename) is not str:
            raise TypeError("load_yaml() takes a file name")
        try:
            path = confined(xacro.abs_filename_spec(filename), "YAML file")
        except xacro.XacroException as exc:
            raise UnsafeExpression(str(exc)) from None
        try:
            data = load_file(path, budget)
        except (OSError, YamlError) as exc:
            raise UnsafeExpression(f"YAML file {_short(filename)!r}: {exc}") from None
        xacro.all_includes.append(path)
        return data

    def xacro_arg(name):
        try:
            return xacro.substitution_args_context["arg"][name]
        except (KeyError, TypeError):
            raise UnsafeExpression(f"xacro.arg({_short(name)!r}): no such argument") from None

    def abs_filename(spec):
        if type(spec) is not str:
            raise TypeError("abs_filename() takes a file name")
        return xacro.abs_filename_spec(spec)

    def run(expr, scope) -> object:
        if not isinstance(expr, str):
            raise UnsafeExpression("an expression must be text")
        return evaluate(expr, scope=scope, budget=budget)

    def safe_eval(expr, globals, locals=None):
        table = globals if locals is None else locals
        scope = default_scope(table.__getitem__, arg=xacro_arg, load_yaml=load_yaml,
                              abs_filename=abs_filename)
        try:
            return run(expr, scope)
        except UnsafeExpression as exc:
            raise xacro.XacroException(f"refused expression {_short(expr)!r}: {exc}") from None

    def subst_eval(s, context):
        args = context.setdefault("arg", {})

        def lookup(n):
            if n in args:
                return sa.convert_value(args[n], "auto")
            raise KeyError(n)

        def arg(name):
            return sa.convert_value(sa._eval_arg(name, args=args), "auto")
        scope = default_scope(lookup, arg=arg, extra_functions={
            "arg": lambda ip, name: arg(name),
            "dirname": lambda ip: sa._eval_dirname(context.get("filename")),
            "find": lambda ip, pkg: find(pkg)})
        try:
            return str(run(s, scope))
        except UnsafeExpression as exc:
            raise sa.SubstitutionException(f"refused $(eval {_short(s)}): {exc}") from None

    def env(resolved, a, args, context):
        raise sa.SubstitutionException(f"$({_short(a)}): a description may not read environment "
                                       "variables; pass the value with --xacro-arg")

    def optenv(resolved, a, args, context):
        return resolved.replace(f"$({a})", " ".join(args[1:]))

    def get_include_files(spec, symbols):
        spec = xacro.abs_filename_spec(str(xacro.eval_text(spec, symbols)))
        if re.search(r"[*[?]+", spec):
            fixed = Path(re.split(r"[*[?]", spec, maxsplit=1)[0])
            folder = fixed if str(fixed).endswith(os.sep) else fixed.parent
            if not roots.allows(folder):
                raise xacro.XacroException(f"include {_short(spec)!r} is outside the robot's "
                                           f"folders ({roots.describe()})")
            names = sorted(glob.glob(spec))
            if len(names) > MAX_GLOB:
                raise xacro.XacroException(f"include {_short(spec)!r} names {len(names)} "
                                           f"files, more than {MAX_GLOB}")
        else:
            names = [spec]
        for f in names:
            confined(f, "include")
            xacro.all_includes.append(f)
            yield f

    orig_eval_text, orig_macro_call = xacro.eval_text, xacro.handle_macro_call

    def eval_text(text, symbols):
        budget.charge(1 + (len(text) >> 6 if isinstance(text, str) else 0))
        return orig_eval_text(text, symbols)

    def handle_macro_call(node, macros, symbols):
        budget.charge(16)
        return orig_macro_call(node, macros, symbols)

    patches = [(xacro, "safe_eval", safe_eval), (xacro, "get_include_files", get_include_files),
               (xacro, "eval_text", eval_text), (xacro, "handle_macro_call", handle_macro_call),
               (xacro, "load_yaml", load_yaml), (sa, "_eval", subst_eval),
               (sa, "_eval_find", find), (sa, "_env", env), (sa, "_optenv", optenv)]
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in patches]
    saved_find = sa._eval_dict.get("find")
    saved_includes = list(xacro.all_includes)
    for mod, name, value in patches:
        setattr(mod, name, value)
    sa._eval_dict["find"] = find
    try:
        yield read
    finally:
        for mod, name, value in saved:
            setattr(mod, name, value)
        if saved_find is not None:
            sa._eval_dict["find"] = saved_find
        xacro.all_includes[:] = saved_includes


__all__ = ["UnsafeExpression", "evaluate", "safe_xacro"]
