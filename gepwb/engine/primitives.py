"""The function set of the GEP engine: one record per primitive, and the registry.

Each :class:`Primitive` holds everything that must agree for a formula to mean the same thing
everywhere: the vectorised protected numpy form (the numpy evaluator and
:meth:`~gepwb.engine.karva.Formula.evaluate`), the scalar form that the compiled (numba)
evaluator inlines, the exact SymPy form, the readable SymPy form and LaTeX template, the
Python and C templates and helper sources of the code exports, and the interval-bounds
function (:mod:`gepwb.engine.intervals`). The numba dispatch (:mod:`gepwb.engine.kernel_numba`),
the export helper tables and reserved names (:func:`python_reserved_names`,
:func:`c_called_names`) and the CLI's function list (:func:`function_help`) are all generated
from the registry :data:`PRIMITIVES`; nothing else names a primitive.

The built-in set is Table 8.4's (+, -, *, /, power, exp, ln, log, sqrt, x^2, x^3, 1/x), plus sin
and cos (used in the thesis's Eqs. 8.1-8.2) and tanh. Users add their own with
:func:`gepwb.register_primitive` (:mod:`gepwb.engine.extend`).

Protected semantics (``EPS`` = 1e-10):

- ``div(a, b)`` = a / b where |b| > EPS, else 1;  ``inv(x)`` = 1 / x where |x| > EPS, else 1;
- ``ln(x)`` = ln|x| where |x| > EPS, else 0;  ``log10(x)`` likewise;
- ``sqrt(x)`` = sqrt(|x|);  ``pow(a, b)`` = |a|^b.

Everything else is plain. Values that still overflow (exp of a large number, |a|^b with a = 0 and
b < 0) become inf and are penalised by the evaluator: NaN and inf never reach selection.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from dataclasses import replace as _with_field

import numpy as np

from gepwb import portable as pm
from gepwb.engine import intervals as iv
from gepwb.engine import torch_forms as tf
from gepwb.engine.derivatives import BUILTIN_RULES
from gepwb.portable import cos_s, exp_s, log10_s, log_s, power_s, sin_s, tanh_s


class _LazySympy:
    """``sympy``, imported on first use (so the CLI lists the functions without loading it)."""

    def __getattr__(self, name: str):
        import sympy

        return getattr(sympy, name)


sp = _LazySympy()

EPS = 1e-10


@dataclass(frozen=True)
class Primitive:
    """One function of the function set (see the module docstring for each field's use).

    ``numpy``: vectorised protected evaluator; ``scalar``: the same on floats, compilable by
    numba (None: the primitive runs on the numpy evaluator only); ``sympy``: exact SymPy form
    (protection as ``Piecewise``); ``sympy_plain``: readable form for LaTeX; ``latex``: an
    optional LaTeX template (``{0}``, ``{1}`` for the arguments; None: SymPy's printing);
    ``py`` / ``c``: source templates (``c`` None: no C form); ``py_helper`` / ``c_helper``: the
    helper definitions the templates call; ``interval``: input intervals -> output interval
    (None: unknown); ``protected``: the one-line statement of the protection, "" if plain;
    ``guarded_arg``: the argument whose ``|x| <= EPS`` triggers the protection (None: no such
    argument; the envelope's pole rule, :mod:`gepwb.engine.envelope`); ``torch``: the same
    protected function on torch tensors (None: derived from ``sympy`` by the torch export,
    :mod:`gepwb.export.torch_export`); ``label``: the short label of expression-tree figures
    ("": the name; :func:`tree_label`); ``derivative``: the partial derivatives as trees
    (:mod:`gepwb.engine.derivatives`; None: unknown, shape constraints then not certified).
    """

    name: str
    arity: int
    numpy: Callable[..., np.ndarray]
    sympy: Callable[..., sp.Expr]
    scalar: Callable[..., float] | None
    sympy_plain: Callable[..., sp.Expr]
    py: str
    c: str | None
    py_helper: str = ""
    c_helper: str = ""
    interval: Callable[..., iv.Interval] | None = None
    protected: str = ""
    aliases: tuple[str, ...] = ()
    latex: str | None = None
    guarded_arg: int | None = None
    torch: Callable[..., object] | None = None
    label: str = ""
    #: the partial derivatives (one tree per argument) from the argument trees; None: no
    #: rule, so a shape constraint through this primitive is never certified
    #: (:mod:`gepwb.engine.derivatives`)
    derivative: Callable[..., tuple] | None = None

    def __reduce__(self):  # pickled by name: a fitted model holds no functions
        return (primitive, (self.name,))


# ----------------------------------------------------------------------------- protected forms


def _where_ok(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ok = np.abs(x) > EPS
    return ok, np.where(ok, x, 1.0)


def _div(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ok, safe = _where_ok(b)
    return np.where(ok, a / safe, 1.0)


def _inv(x: np.ndarray) -> np.ndarray:
    ok, safe = _where_ok(x)
    return np.where(ok, 1.0 / safe, 1.0)


def _ln(x: np.ndarray) -> np.ndarray:
    ok, safe = _where_ok(x)
    return np.where(ok, pm.log(np.abs(safe)), 0.0)


def _log10(x: np.ndarray) -> np.ndarray:
    ok, safe = _where_ok(x)
    return np.where(ok, pm.log10(np.abs(safe)), 0.0)


def _pow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return pm.power(np.abs(a), b)


# scalar forms, inlined by the compiled evaluator (numba); the same formulas as above
def _s_add(a: float, b: float) -> float:
    return a + b


def _s_sub(a: float, b: float) -> float:
    return a - b


def _s_mul(a: float, b: float) -> float:
    return a * b


def _s_div(a: float, b: float) -> float:
    return a / b if abs(b) > EPS else 1.0


def _s_pow(a: float, b: float) -> float:
    return power_s(abs(a), b)


def _s_exp(x: float) -> float:
    return exp_s(x)


def _s_ln(x: float) -> float:
    return log_s(abs(x)) if abs(x) > EPS else 0.0


def _s_log10(x: float) -> float:
    return log10_s(abs(x)) if abs(x) > EPS else 0.0


def _s_sqrt(x: float) -> float:
    return math.sqrt(abs(x))


def _s_sq(x: float) -> float:
    return x * x


def _s_cube(x: float) -> float:
    return x * x * x


def _s_inv(x: float) -> float:
    return 1.0 / x if abs(x) > EPS else 1.0


def _s_sin(x: float) -> float:
    return sin_s(x)


def _s_cos(x: float) -> float:
    return cos_s(x)


def _s_tanh(x: float) -> float:
    return tanh_s(x)


def _real_number(x: sp.Expr) -> bool:
    """True for a concrete, finite real number: the protection can then be decided now."""
    return bool(x.is_number and x.is_finite and x.is_real)


def _guarded(x: sp.Expr, value: Callable[[], sp.Expr], fallback: int) -> sp.Expr:
    """``value()`` where |x| > EPS, else ``fallback`` (decided now when x is a number, and
    then ``value`` is never built: SymPy raises on Float / Float(0))."""
    if _real_number(x):
        return value() if abs(float(x)) > EPS else sp.Integer(fallback)
    return sp.Piecewise((value(), sp.Abs(x) > EPS), (sp.Integer(fallback), True))


def _py_helper(name: str, args: str, value: str, fallback: str, doc: str) -> str:
    """Source of a protected numpy helper: ``value`` where |guard| > EPS, else ``fallback``
    (the guard is the last argument)."""
    guard = args.split(", ")[-1]
    safe = f"np.where(ok, {guard}, 1.0)"
    return (f'def {name}({args}):\n    """{doc}"""\n    ok = np.abs({guard}) > EPS\n'
            f"    return np.where(ok, {value.format(safe)}, {fallback})\n")


def _c_helper(name: str, args: str, value: str, fallback: str) -> str:
    """Source of a protected C helper, the same rule as :func:`_py_helper`."""
    guard = args.split(", ")[-1]
    params = ", ".join(f"double {a}" for a in args.split(", "))
    return (f"static inline double {name}({params})\n"
            f"{{\n    return fabs({guard}) > GEPWB_EPS ? {value} : {fallback};\n}}")


def _builtins() -> tuple[Primitive, ...]:
    P = Primitive
    lg = "ln|x| is 0 where |x| <= 1e-10"
    return (
        P("add", 2, np.add, lambda a, b: a + b, _s_add, lambda a, b: a + b,
          "({0} + {1})", "({0} + {1})", interval=iv.add, aliases=("+",), torch=tf.add, label="+"),
        P("sub", 2, np.subtract, lambda a, b: a - b, _s_sub, lambda a, b: a - b,
          "({0} - {1})", "({0} - {1})", interval=iv.sub, aliases=("-",), torch=tf.sub, label="−"),
        P("mul", 2, np.multiply, lambda a, b: a * b, _s_mul, lambda a, b: a * b,
          "({0} * {1})", "({0} * {1})", interval=iv.mul, aliases=("*",), torch=tf.mul, label="×"),
        P("div", 2, _div, lambda a, b: _guarded(b, lambda: a / b, 1), _s_div, lambda a, b: a / b,
          "_pdiv({0}, {1})", "gepwb_pdiv({0}, {1})",
          _py_helper("_pdiv", "a, b", "a / {}", "1.0",
                     "a / b, and 1 where |b| <= EPS (protected division)."),
          _c_helper("gepwb_pdiv", "a, b", "a / b", "1.0"),
          iv.div, "a / b is 1 where |b| <= 1e-10", ("/",), guarded_arg=1, torch=tf.div, label="÷"),
        P("pow", 2, _pow, lambda a, b: sp.Abs(a) ** b, _s_pow, lambda a, b: sp.Abs(a) ** b,
          "np.power(np.abs({0}), {1})", "pow(fabs({0}), {1})", interval=iv.pow_,
          aliases=("^", "**", "power"), torch=tf.pow_, label="^"),
        P("exp", 1, pm.exp, lambda x: sp.exp(x), _s_exp, lambda x: sp.exp(x),
          "np.exp({0})", "exp({0})", interval=iv.exp, torch=tf.exp),
        P("ln", 1, _ln, lambda x: _guarded(x, lambda: sp.log(sp.Abs(x)), 0), _s_ln,
          lambda x: sp.log(sp.Abs(x)), "_pln({0})", "gepwb_pln({0})",
          _py_helper("_pln", "x", "np.log(np.abs({}))", "0.0",
                     "ln|x|, and 0 where |x| <= EPS (protected natural logarithm)."),
          _c_helper("gepwb_pln", "x", "log(fabs(x))", "0.0"), iv.ln, lg, ("log",),
          guarded_arg=0, torch=tf.ln),
        P("log10", 1, _log10, lambda x: _guarded(x, lambda: sp.log(sp.Abs(x), 10), 0), _s_log10,
          lambda x: sp.log(sp.Abs(x), 10), "_plog10({0})", "gepwb_plog10({0})",
          _py_helper("_plog10", "x", "np.log10(np.abs({}))", "0.0",
                     "log10|x|, and 0 where |x| <= EPS (protected decimal logarithm)."),
          _c_helper("gepwb_plog10", "x", "log10(fabs(x))", "0.0"), iv.log10,
          lg.replace("ln", "log10"), guarded_arg=0, torch=tf.log10, label="log"),
        P("sqrt", 1, lambda x: np.sqrt(np.abs(x)), lambda x: sp.sqrt(sp.Abs(x)), _s_sqrt,
          lambda x: sp.sqrt(sp.Abs(x)), "np.sqrt(np.abs({0}))", "sqrt(fabs({0}))",
          interval=iv.sqrt, torch=tf.sqrt, label="√"),
        P("sq", 1, np.square, lambda x: x**2, _s_sq, lambda x: x**2, "np.square({0})",
          "(({0}) * ({0}))", interval=iv.sq, aliases=("x2", "x^2", "square"),
          torch=tf.sq, label="x²"),
        P("cube", 1, lambda x: x * x * x, lambda x: x**3, _s_cube, lambda x: x**3,
          "(({0}) * ({0}) * ({0}))", "(({0}) * ({0}) * ({0}))", interval=iv.cube,
          aliases=("x3", "x^3"), torch=tf.cube, label="x³"),
        P("inv", 1, _inv, lambda x: _guarded(x, lambda: 1 / x, 1), _s_inv, lambda x: 1 / x,
          "_pinv({0})", "gepwb_pinv({0})",
          _py_helper("_pinv", "x", "1.0 / {}", "1.0",
                     "1 / x, and 1 where |x| <= EPS (protected inverse)."),
          _c_helper("gepwb_pinv", "x", "1.0 / x", "1.0"), iv.inv,
          "1 / x is 1 where |x| <= 1e-10", ("1/x", "reciprocal"),
          guarded_arg=0, torch=tf.inv, label="1/x"),
        P("sin", 1, pm.sin, lambda x: sp.sin(x), _s_sin, lambda x: sp.sin(x),
          "np.sin({0})", "sin({0})", interval=iv.sin, torch=tf.sin),
        P("cos", 1, pm.cos, lambda x: sp.cos(x), _s_cos, lambda x: sp.cos(x),
          "np.cos({0})", "cos({0})", interval=iv.cos, torch=tf.cos),
        P("tanh", 1, pm.tanh, lambda x: sp.tanh(x), _s_tanh, lambda x: sp.tanh(x),
          "np.tanh({0})", "tanh({0})", interval=iv.tanh, torch=tf.tanh),
    )


# ----------------------------------------------------------------------------- the registry

#: every primitive known, by name, in registration order (built-ins first); a live dict
PRIMITIVES: dict[str, Primitive] = {
    p.name: _with_field(p, derivative=BUILTIN_RULES[p.name]) for p in _builtins()}
BUILTIN_NAMES = tuple(PRIMITIVES)
ALL_FUNCTIONS = BUILTIN_NAMES  # Table 8.4's set plus sin, cos (Eqs. 8.1-8.2) and tanh
DEFAULT_FUNCTIONS = ("add", "sub", "mul", "div")
_VERSION = [0]  # bumped on every change, so generated tables know when to rebuild


def registry_version() -> int:
    return _VERSION[0]


def add_primitive(prim: Primitive, replace: bool = False) -> Primitive:
    """Put a record into the registry (:mod:`gepwb.engine.extend` builds user records)."""
    if not replace and prim.name in PRIMITIVES:
        raise ValueError(f"a primitive named {prim.name!r} is already registered")
    taken = aliases()
    for a in prim.aliases:
        if taken.get(a, prim.name) != prim.name:
            raise ValueError(f"alias {a!r} already names {taken[a]!r}")
    PRIMITIVES[prim.name] = prim
    _VERSION[0] += 1
    return prim


def remove_primitive(name: str) -> None:
    """Take a record out of the registry: every generated table then forgets it."""
    if name not in PRIMITIVES:
        raise ValueError(f"no primitive named {name!r} is registered")
    del PRIMITIVES[name]
    _VERSION[0] += 1


def primitive(name: str) -> Primitive:
    """The registered record called ``name`` (also how pickled records come back)."""
    try:
        return PRIMITIVES[name]
    except KeyError:
        raise ValueError(f"primitive {name!r} is not registered in this process "
                         "(register it with gepwb.register_primitive first)") from None


class ByValue:
    """Carries a user's record to a worker process by value (``cloudpickle``, as joblib's loky
    and dask use, pickles its functions); unpickling registers it there if it is missing, so
    the records that follow by name resolve."""

    def __init__(self, record: Primitive) -> None:
        self.record = record

    def __reduce__(self):
        from dataclasses import fields

        return (_restore, ({f.name: getattr(self.record, f.name) for f in fields(Primitive)},))


def _restore(values: dict) -> Primitive:
    if values["name"] not in PRIMITIVES:
        add_primitive(Primitive(**values))
    return PRIMITIVES[values["name"]]


def aliases() -> dict[str, str]:
    """Aliases accepted from users (``--functions +,-,*,/,sqrt``), from the records."""
    return {a: p.name for p in PRIMITIVES.values() for a in p.aliases}


def guarded_args() -> dict[str, int]:
    """Primitives whose protection can trigger, and the argument that triggers it."""
    return {p.name: p.guarded_arg for p in PRIMITIVES.values() if p.guarded_arg is not None}


def tree_label(name: str) -> str:
    """The label of an expression-tree node: the record's ``label``, else its name."""
    p = PRIMITIVES.get(name)
    return (p.label or p.name) if p is not None else name


def function_help() -> str:
    """The function list shown by the CLI: names, then aliases."""
    al = aliases()
    return f"{','.join(PRIMITIVES)} (or {','.join(al)})" if al else ",".join(PRIMITIVES)


_DEF = re.compile(r"^\s*def\s+([A-Za-z_]\w*)", re.M)
_CALL = re.compile(r"(?<![\w.])([A-Za-z_]\w*)\s*[(.]")


def python_reserved_names() -> frozenset[str]:
    """Names the Python templates and helpers of the registered primitives define or call."""
    out: set[str] = set()
    for p in PRIMITIVES.values():
        out |= set(_DEF.findall(p.py_helper)) | set(_CALL.findall(p.py))
    return frozenset(out)


def c_called_names() -> frozenset[str]:
    """Names the C templates and helpers of the registered primitives define or call."""
    out: set[str] = set()
    for p in PRIMITIVES.values():
        out |= set(_CALL.findall(p.c or "")) | set(_CALL.findall(p.c_helper))
    return frozenset(out) - {"return", "static", "inline", "double"}


def resolve_functions(names: Sequence[str] | str) -> tuple[Primitive, ...]:
    """Look up a user's function list (names or aliases; a comma-separated string is fine)."""
    if isinstance(names, str):
        names = [n for n in names.split(",") if n.strip()]
    al = aliases()
    out: list[Primitive] = []
    for raw in names:
        if isinstance(raw, Primitive):
            raw = raw.name
        key = al.get(raw.strip(), raw.strip())
        if key not in PRIMITIVES:
            raise ValueError(
                f"unknown function {raw!r}; choose from {', '.join(PRIMITIVES)} "
                f"or the aliases {', '.join(al)}"
            )
        if PRIMITIVES[key] not in out:
            out.append(PRIMITIVES[key])
    if not out:
        raise ValueError("the function set is empty")
    return tuple(out)
