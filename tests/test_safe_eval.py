"""The expression evaluator descriptions run in (kincal_pin.io.safe_eval): values are plain
data only, calls name a fixed table, every result and the total work are bounded.

The oracle for "runs no code" is independent of the evaluator: a Python audit hook (PEP 578)
records every ``os.system``, ``subprocess.Popen``, ``open``, ``exec``, ``import`` ... the
interpreter performs while an expression is evaluated; none may appear. The oracle for
"values are plain data" is a type walk written here, not the evaluator's own measure."""

import ast
import sys
import time
import warnings

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kincal_pin.io import safe_eval
from kincal_pin.io.safe_eval import Budget, Limits, UnsafeExpression, default_scope, evaluate

#: audit events that mean code ran or a file was touched (ast.parse's own "compile" excluded)
DANGEROUS = ("os.system", "subprocess.Popen", "open", "exec", "import", "os.exec", "os.spawn",
             "os.posix_spawn", "os.fork", "os.remove", "os.rename", "shutil.", "socket.",
             "ctypes.", "object.__getattr__", "object.__setattr__", "builtins.input",
             "code.__new__", "function.__new__", "sys._getframe", "os.listdir", "os.scandir",
             "glob.glob", "pathlib.", "os.chdir", "os.kill", "marshal.", "pickle.")
_EVENTS: list = []
_WATCH = [False]


def _hook(event, args):
    if _WATCH[0] and event.startswith(DANGEROUS):
        _EVENTS.append((event, str(args)[:120]))


sys.addaudithook(_hook)

PLAIN = (type(None), bool, int, float, str)


def _plain(v, depth=0):
    assert depth < 200
    if type(v) in PLAIN:
        return True
    if type(v) in (list, tuple, set):
        return all(_plain(x, depth + 1) for x in v)
    if type(v) is dict:
        return all(_plain(k, depth + 1) and _plain(x, depth + 1) for k, x in v.items())
    return False


def _xacro_like_lookup():
    """A namespace like xacro's: properties, and the very objects xacro puts in its table
    (its ``python`` dict of builtins with type and vars, math, the functions)."""
    import xacro
    table = dict(xacro._global_symbols)
    table.update({"x": 1.5, "s": "abc", "L": [1, 2, 3], "D": {"a": 1, "__class__": 2},
                  "f": len, "o": object(), "T": type})
    return table.__getitem__


def _run(expr):
    """Evaluate under the audit watch; returns ("ok", value) or ("error", exception)."""
    lookup = _xacro_like_lookup()
    budget = Budget(Limits(max_steps=200_000, max_seconds=2.0))
    _EVENTS.clear()
    _WATCH[0] = True
    try:
        out = ("ok", evaluate(expr, lookup, budget=budget))
    except (UnsafeExpression, NameError, TypeError, ValueError, ArithmeticError, KeyError,
            IndexError, AttributeError) as exc:
        out = ("error", exc)
    finally:
        _WATCH[0] = False
    assert not _EVENTS, f"{expr!r} performed {_EVENTS}"
    if out[0] == "ok":
        assert _plain(out[1]), f"{expr!r} gave a value that is not plain data: {out[1]!r:.80}"
    return out


# --------------------------------------------------------------------------- the issue's payloads
ISSUE_PAYLOAD = ("[GA(GA(c,'__init__'),'__globals__')['system']('touch X') for V in "
                 "[list(map(python['vars'],[python['type']]))[0]] for O in "
                 "[V['mro'](python['tuple'])[1]] "
                 "for GA in [list(map(python['vars'],[O]))[0]['__getattribute__']] for c in "
                 "V['__subclasses__'](O) if GA(c,'__name__')=='_wrap_close']")


@pytest.mark.parametrize("expr", [
    ISSUE_PAYLOAD,
    ISSUE_PAYLOAD.replace("python['vars']", "python.get('vars')").replace(
        "python['type']", "python.get('type')").replace("python['tuple']", "python.get('tuple')"),
    "python['vars']", "python.get('vars')", "python.vars", "list(python.values())",
    "[v for v in python]", "dict(python)", "{**python}", "python.items()",
    "list(map(python['vars'], [1]))", "sorted([1], key=python['vars'])", "max([1], key=len)",
    "f(1)", "f", "o", "T(1)", "T", "(1).__class__",
    "''.__class__.__mro__", "L.__len__()", "[].append", "s.format(1)", "s.format_map({})",
    "s.join.__self__", "getattr(1, 'real')", "vars()", "type(1)", "__import__('os')",
    "[c for c in ().__class__.__base__.__subclasses__()]", "(lambda: 1)()",
    "python.type(1).mro()", "math.__dict__", "xacro.load_yaml.__globals__",
    "[x for x in [python]][0]['vars']", "(python if 1 else 0)['vars']",
    "[python][0].get('vars')", "python.get.__self__", "{1: python}[1]['vars']",
    "len.__call__(1)", "map(f, [1])", "filter(T, [1])", "map(python.vars, [1])",
    "x.real", "x.hex()", "(1).bit_length()", "s.encode()", "s.__mod__(1)",
])
def test_ways_out_are_closed(expr):
    kind, value = _run(expr)
    assert kind == "error", f"{expr!r} evaluated to {value!r:.80}"


def test_the_issues_payload_is_refused_by_name_not_by_accident():
    kind, exc = _run(ISSUE_PAYLOAD)
    assert isinstance(exc, UnsafeExpression) and "namespace" in str(exc)


@pytest.mark.parametrize("expr, limit", [
    ("'a'.ljust(10**10)", "width"), ("'a'.rjust(10**10)", "width"), ("'a'.zfill(10**10)", "width"),
    ("'a'.center(10**10)", "width"), ("'%0999999999d' % 1", "width"),
    ("'%*d' % (10**9, 1)", "width"), ("python.sum(python.range(10**12))", "range"),
    ("math.factorial(10**7)", "factorial"), ("math.comb(10**6, 5 * 10**5)", "comb"),
    ("math.perm(10**6, 10**5)", "perm"), ("math.prod(range(1, 10**5))", "integer"),
    ("math.lcm(*range(1, 10**5))", "integer"), ("round(5, -10**8)", "round"),
    ("[i for i in range(10**6) for j in range(10**6)]", "items"),
    ("[1 for i in range(999999) for j in range(999999)]", "budget"),
    ("'a' * 10**10", "items"), ("9 ** 9 ** 9", "large"), ("1 << 10**9", "large"),
    ("sum([[1] * 1000] * 1000, [])", "items"), ("str([[[0] * 100] * 100] * 100)", "items"),
    ("('x' * 20).replace('', 'y' * 100000)", "large"),
    ("('\\t' * 1000).expandtabs(10**6)", "large"),
    ("'-'.join(['a' * 100000] * 20)", "large"),
    ("-" * 100_000 + "1", "too long"), ("-" * 5000 + "1", "nested"),
    ("(" * 300 + "1" + ")" * 300, "nested"),
])
def test_every_result_and_the_work_are_bounded(expr, limit):
    t0 = time.perf_counter()
    kind, exc = _run(expr)
    assert time.perf_counter() - t0 < 5
    assert kind == "error" and limit in str(exc), (expr, exc)
    assert len(str(exc)) < 300  # the message quotes the expression shortened


def test_a_budget_is_shared_by_many_expressions():
    """A string doubled through + over 39 properties: each step small, the sum refused."""
    budget = Budget()
    props = {"p0": "ab"}
    with pytest.raises(UnsafeExpression, match="too large"):
        for k in range(1, 40):
            props[f"p{k}"] = evaluate(f"p{k - 1} + p{k - 1}", props.__getitem__, budget=budget)
    budget = Budget(Limits(max_steps=1000))
    with pytest.raises(UnsafeExpression, match="KINCAL_XACRO_STEPS"):
        for _ in range(1000):
            evaluate("[1, 2, 3] + [4]", budget=budget)


def test_time_budget_ends_slow_work():
    budget = Budget(Limits(max_seconds=0.2, max_steps=10**9))
    t0 = time.perf_counter()
    with pytest.raises(UnsafeExpression, match="time budget of 0.2 s"):
        evaluate("[len([j for j in range(999)]) for i in range(999)]", budget=budget)
    assert time.perf_counter() - t0 < 2


@pytest.mark.parametrize("expr, value", [
    ("pi / 4", 3.141592653589793 / 4), ("radians(90) if x > 0.5 else 0", 1.5707963267948966),
    ("python.sum([i * 2 for i in python.range(3)]) + len([1, 2])", 8),
    ("'%s_%d' % ('l', 2)", "l_2"), ("'%.3f' % x", "1.500"), ("f'{x:.2f}'", "1.50"),
    ("math.sqrt(16)", 4.0), ("max(1, 2) - fabs(-1)", 1.0),
    ("list(map(float, '1 2'.split()))", [1.0, 2.0]),
    ("[a for a in L if a > 1]", [2, 3]), ("{k: v for k, v in zip('ab', L)}", {"a": 1, "b": 2}),
    ("D.a + D['a']", 2), ("s.upper() + s[::-1]", "ABCcba"), ("dict(a=1).get('b', 3)", 3),
    ("xacro.tokenize('a,b;c')", ["a", "b", "c"]), ("sorted(L, reverse=True)", [3, 2, 1]),
    ("'b' in s and not 'z' in s", True), ("python.abs(-2) ** 10", 1024), ("int('12') // 5", 2),
    ("math.factorial(20)", 2432902008176640000), ("filter(None, [0, 1, ''])", [1]),
    ("xacro.dotify({'a': {'b': 2}}).a.b", 2),
    ("D['__class__'] + D.__class__",
     4),  # a dict key is data, whatever its name ("true and True", True), ("divmod(7, 2)", (3, 1)),
])
def test_what_descriptions_use_still_evaluates(expr, value):
    kind, got = _run(expr)
    assert kind == "ok", got
    assert got == value


# --------------------------------------------------------------------------- fuzzing the grammar
NAMES = ["python", "math", "xacro", "x", "s", "L", "D", "f", "o", "T", "len", "vars", "type",
         "map", "str", "sorted", "sin", "load_yaml", "pi", "__class__", "c"]
ATTRS = ["get", "vars", "type", "__class__", "__globals__", "__subclasses__", "mro", "items",
         "format", "upper", "join", "sqrt", "load_yaml", "a", "real", "__init__", "split",
         "__getattribute__", "values", "keys", "tuple", "__builtins__"]
STRINGS = ["'vars'", "'type'", "'__globals__'", "'__class__'", "'system'", "'a'", "'__init__'",
           "'__subclasses__'", "'{0.__class__}'", "'mro'"]


def _grammar():
    leaf = st.one_of(st.sampled_from(NAMES), st.sampled_from(STRINGS),
                     st.integers(-3, 10).map(str))

    def extend(inner):
        return st.one_of(
            st.tuples(inner, st.sampled_from(ATTRS)).map(lambda t: f"{t[0]}.{t[1]}"),
            st.tuples(inner, inner).map(lambda t: f"{t[0]}[{t[1]}]"),
            st.tuples(inner,
                      st.lists(inner, max_size=2)).map(lambda t: f"{t[0]}({', '.join(t[1])})"),
            st.tuples(inner, inner).map(lambda t: f"[{t[0]} for c in {t[1]}]"),
            st.tuples(inner, inner).map(lambda t: f"({t[0]} if 1 else {t[1]})"),
            st.lists(inner, max_size=3).map(lambda xs: f"[{', '.join(xs)}]"),
            st.tuples(inner, inner).map(lambda t: f"{{{t[0]}: {t[1]}}}"),
            st.tuples(inner, inner).map(lambda t: f"{t[0]} + {t[1]}"),
            st.tuples(inner, inner).map(lambda t: f"map({t[0]}, {t[1]})"),
            st.tuples(inner, inner).map(lambda t: f"sorted({t[0]}, key={t[1]})"),
        )
    return st.recursive(leaf, extend, max_leaves=12)


@settings(max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck))
@given(_grammar())
def test_fuzzed_expressions_run_no_code_and_give_plain_data(expr):
    try:
        ast.parse(expr, mode="eval")
    except SyntaxError:
        return
    _run(expr)  # asserts: no dangerous audit event, and a value is plain data


def test_every_table_function_gives_plain_data_or_an_error():
    """Each function and method of the tables, called with a spread of plain arguments."""
    samples = [0, 1, -1, 2.5, "ab", "", [1, 2], (1,), {"a": 1}, True, None, [[1], [2]]]
    ip = safe_eval._Interpreter(default_scope(), Budget())
    tables = [safe_eval.MATH_FUNCTIONS, safe_eval.PYTHON_FUNCTIONS,
              safe_eval._xacro_functions(lambda n: "1", None, None)]
    count = 0
    _WATCH[0] = True
    try:
        for table in tables:
            for name, fn in table.items():
                for args in [(), *[(a,) for a in samples],
                             *[(a, b) for a in samples[:6] for b in samples[:6]]]:
                    try:
                        out = fn(ip, *args)
                    except Exception:
                        continue
                    count += 1
                    assert _plain(out), (name, args, out)
        for cls, methods in safe_eval.METHODS.items():
            obj = {str: "a,b", list: [1, 2], tuple: (1, 2), dict: {"a": 1}, set: {1}}[cls]
            for name, fn in methods.items():
                for args in [(), *[(a,) for a in samples]]:
                    try:
                        out = fn(ip, obj, *args)
                    except Exception:
                        continue
                    count += 1
                    assert _plain(out), (cls, name, args, out)
    finally:
        _WATCH[0] = False
    assert not _EVENTS, _EVENTS
    assert count > 500  # the sweep really called them


def _benign():
    """Expressions of the safe subset, to compare with Python's own eval."""
    leaf = st.one_of(st.integers(-5, 9).map(str), st.sampled_from(
        ["x", "pi", "2.5", "s", "L", "'q'", "True", "None", "D"]))

    def extend(inner):
        return st.one_of(
            st.tuples(inner,
                      st.sampled_from(["+", "-", "*", "/", "//", "%", "**", "<", "==", "and", "or",
                                       "in"]),
                      inner).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
            st.tuples(st.sampled_from(["-", "not ", "+"]), inner).map(lambda t: f"({t[0]}{t[1]})"),
            st.tuples(st.sampled_from(["len", "abs", "str", "float", "int", "sorted", "min", "max",
                                       "math.sqrt", "sin", "round", "list", "bool"]), inner)
            .map(lambda t: f"{t[0]}({t[1]})"),
            st.tuples(inner, inner).map(lambda t: f"{t[0]}[{t[1]}]"),
            st.tuples(inner, inner, inner).map(lambda t: f"({t[0]} if {t[1]} else {t[2]})"),
            st.tuples(inner, inner).map(lambda t: f"[{t[0]} for i in {t[1]}]"),
            st.lists(inner, max_size=3).map(lambda xs: f"[{', '.join(xs)}]"),
            st.tuples(inner,
                      st.sampled_from(["upper", "split",
                                       "strip"])).map(lambda t: f"{t[0]}.{t[1]}()"),
        )
    return st.recursive(leaf, extend, max_leaves=8)


@settings(max_examples=1500, deadline=None, suppress_health_check=list(HealthCheck))
@given(_benign())
def test_the_safe_subset_agrees_with_python(expr):  # noqa: C901
    warnings.simplefilter("ignore", SyntaxWarning)  # (Python warns of 1[2] before raising)
    """Differential oracle: where Python's eval gives plain data, ours gives the same value;
    where Python raises, so do we (small values only: the limits are not in play here)."""
    import math
    names = {"x": 1.5, "s": "ab c", "L": [1, 2, 3], "D": {"a": 1}, "pi": math.pi,
             "sin": math.sin, "math": math}
    try:
        want = ("ok", eval(expr, {"__builtins__": __builtins__, **names}))
    except Exception as exc:
        want = ("error", type(exc))
    if want[0] == "ok" and not _plain(want[1]):
        return  # (a complex from (-1) ** 0.5 and the like: refused by us, rightly)
    if want[0] == "ok" and "**" in expr and isinstance(want[1],
                                                       int) and want[1].bit_length() > 4096:
        return
    got = _run_lookup(expr, {k: v for k, v in names.items() if k in ("x", "s", "L", "D")})
    assert got[0] == want[0], (expr, want, got)
    if want[0] == "ok":
        assert got[1] == want[1] or (got[1] != got[1] and want[1] != want[1]), (expr, want, got)


def _run_lookup(expr, table):
    try:
        return ("ok", evaluate(expr, table.__getitem__, budget=Budget(Limits(max_steps=10**6))))
    except Exception as exc:  # noqa: BLE001 - compared with Python's own failure
        return ("error", type(exc))
