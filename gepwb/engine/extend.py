"""The public extension points: :func:`register_primitive` and :func:`unregister_primitive`.

As gplearn's ``make_function``, a user adds a function to the GEP function set from Python
without editing gepwb::

    import numpy as np, sympy as sp, gepwb
    gepwb.register_primitive("sinh", 1, numpy=np.sinh, sympy=sp.sinh, c="sinh({0})")
    gepwb.GEPRegressor(functions="+,-,*,sinh").fit(X, y)

What is not given is derived from the SymPy builder: the Python template by SymPy's numpy
printer, the C template by ``sympy.ccode`` (or none when SymPy has no C form), the LaTeX form
by ``sympy.latex``. A missing ``interval`` means the bounds are unknown. The compiled evaluator
inlines ``scalar`` (or ``numpy`` itself, when numba can compile it on floats); a primitive that
numba cannot compile runs on the numpy evaluator, said once as a warning.

The new record is pickled by name, so a fitted model that uses it unpickles wherever the same
primitive is registered.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from gepwb.engine.primitives import PRIMITIVES, Primitive, add_primitive, remove_primitive

_ARG = re.compile(r"\b_gepwb_arg(\d)\b")


def _template(source: str) -> str:
    """Printed code in the placeholder symbols -> a ``str.format`` template."""
    escaped = source.replace("{", "{{").replace("}", "}}")
    return "(" + _ARG.sub(lambda m: "{" + m.group(1) + "}", escaped) + ")"


def _placeholders(arity: int) -> list[sp.Symbol]:
    return [sp.Symbol(f"_gepwb_arg{k}", real=True) for k in range(arity)]


def derive_python(sympy_fn: Callable[..., sp.Expr], arity: int) -> str:
    """A numpy source template of the SymPy form (module ``np``)."""
    src = NumPyPrinter().doprint(sympy_fn(*_placeholders(arity)))
    return _template(src.replace("numpy.", "np."))


def derive_c(sympy_fn: Callable[..., sp.Expr], arity: int) -> str | None:
    """A C99 template of the SymPy form, or None when SymPy cannot print it as C."""
    try:
        src = sp.ccode(sympy_fn(*_placeholders(arity)), standard="c99")
    except Exception:  # noqa: BLE001 - SymPy raises several kinds for "not supported"
        return None
    return None if "Not supported" in src else _template(src)


def _latex_function(name: str, template: str, arity: int) -> Callable[..., sp.Expr]:
    """A readable SymPy form printed by the user's LaTeX template."""

    def _latex(self, printer) -> str:  # SymPy's printer hook
        return template.format(*(printer._print(a) for a in self.args))

    cls = type(f"gepwb_{name}", (sp.Function,), {"nargs": arity, "_latex": _latex})
    return lambda *args: cls(*args)


def register_primitive(
    name: str,
    arity: int,
    *,
    numpy: Callable,
    sympy: Callable[..., sp.Expr],
    c: str | None = None,
    latex: str | None = None,
    python: str | None = None,
    interval: Callable | None = None,
    scalar: Callable | None = None,
    protected: str = "",
    aliases: tuple[str, ...] = (),
    guarded_arg: int | None = None,
    torch: Callable | None = None,
    label: str = "",
    replace: bool = False,
    derivative: Callable | None = None,
) -> Primitive:
    """Add a primitive to the function set; returns its record.

    ``numpy(*arrays)`` is the (protected) vectorised form and the reference semantics;
    ``sympy(*exprs)`` its exact SymPy form; ``c`` / ``python`` source templates with ``{0}``,
    ``{1}`` for the arguments (the Python one may use ``np``); ``latex`` a LaTeX template;
    ``interval(*(lo, hi))`` the output interval over the input intervals; ``scalar`` a
    float -> float form numba can compile (default: try ``numpy`` on floats); ``guarded_arg``
    the argument whose ``|x| <= 1e-10`` triggers the protection (the envelope's pole rule);
    ``torch`` the same function on torch tensors (default: derived from ``sympy`` when the
    torch export needs it, :func:`gepwb.export.torch_export.derive_torch`); ``label`` the
    expression-tree label (default: the name); ``derivative(*trees)`` the partial derivative
    of each argument as expression trees (:mod:`gepwb.engine.derivatives`, e.g. for cosh:
    ``lambda x: (("f", "sinh", (x,)),)``; default: none, so a shape constraint through it is
    never certified).
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a primitive's name must be an identifier, got {name!r}")
    if arity not in (1, 2):
        raise ValueError(f"arity must be 1 or 2, got {arity!r}")
    if not callable(numpy) or not callable(sympy):
        raise ValueError("numpy= and sympy= must be callables")
    if guarded_arg is not None and guarded_arg not in range(arity):
        raise ValueError(f"guarded_arg must be an argument index below {arity}, "
                         f"got {guarded_arg!r}")
    if torch is not None and not callable(torch):
        raise ValueError("torch= must be a callable")
    if derivative is not None and not callable(derivative):
        raise ValueError("derivative= must be a callable")
    plain = _latex_function(name, latex, arity) if latex else sympy
    prim = Primitive(
        name=name, arity=int(arity), numpy=numpy, sympy=sympy,
        scalar=scalar if scalar is not None else numpy, sympy_plain=plain,
        py=python if python is not None else derive_python(sympy, arity),
        c=c if c is not None else derive_c(sympy, arity),
        interval=interval, protected=protected, aliases=tuple(aliases), latex=latex,
        guarded_arg=guarded_arg, torch=torch, label=label, derivative=derivative,
    )
    return add_primitive(prim, replace=replace)


def unregister_primitive(name: str) -> None:
    """Remove a primitive (built-in or registered) from every table gepwb generates."""
    remove_primitive(name)


def registered() -> tuple[str, ...]:
    """Names of every primitive in the registry, in order."""
    return tuple(PRIMITIVES)
