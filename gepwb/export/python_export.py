"""numpy-only Python source of a GEP formula (``formula.py``).

The module the exporter writes needs nothing but numpy: the protected helpers (``_pdiv``,
``_pinv``, ``_pln``, ``_plog10``, with the semantics of :mod:`gepwb.engine.primitives`) are
defined once, and ``model(*, <features>)`` takes the features as keyword arguments (arrays or
scalars, broadcast together) and returns a float array. The code mirrors the order of
operations of :meth:`gepwb.engine.karva.Formula.evaluate` (genes linked left to right, then
``intercept + slope * linked``), so it reproduces the evaluator to rounding.

The tree walker :func:`render_tree` is shared with the C exporter: each primitive's source
template comes from its record, and an argument a template uses twice (``x^2``, ``x^3`` in C)
is first bound to a temporary, so the source never grows exponentially.
"""

from __future__ import annotations

import keyword
import math
import re
from collections.abc import Callable, Sequence

from gepwb.engine.karva import Formula, Tree
from gepwb.engine.primitives import EPS, PRIMITIVES, Primitive
from gepwb.errors import GepwbError
from gepwb.export.names import check_feature_names, code_names, code_reserved
from gepwb.export.protections import Box, Path, Protections, find_protections, operand, plain_python
from gepwb.export.sympy_export import fold_constant, primitives_used

_ATOM = re.compile(r"^(?:[A-Za-z_][A-Za-z0-9_.]*|\(?-?[0-9][0-9.eE+\-]*\)?)$")
_TEMP = re.compile(r"^_[gt][0-9]+$")

def render_tree(
    tree: Tree,
    *,
    template: Callable[[Primitive], str],
    variable: Callable[[int], str],
    constant: Callable[[float], str],
    bind: Callable[[str], str],
    plain: Callable[[Primitive], str | None] | None = None,
    idle: frozenset[Path] = frozenset(),
    path: Path = (),
) -> str:
    """Source of one expression tree.

    ``template(prim)`` gives the primitive's source template (``{0}``, ``{1}`` for arguments);
    ``variable(i)`` and ``constant(v)`` render leaves; ``bind(src)`` emits a statement that
    stores ``src`` in a fresh temporary and returns its name (used for an argument that a
    template repeats and that is not already a name or a literal). A node whose ``path``
    (gene, child, ...) is in ``idle`` (its protection proven idle over the envelope box,
    :mod:`gepwb.export.protections`) uses ``plain(prim)``, the unprotected template, if any.
    A subtree without variables is folded to its value by the evaluator (IEEE semantics, as
    the SymPy forms fold it), so ``np.exp(2.5) * x`` reads ``12.182493960703473 * x``.
    """
    return _render(tree, path, template, variable, constant, bind, plain, idle)[0]


def _render(tree: Tree, path: Path, template: Callable[[Primitive], str],
            variable: Callable[[int], str], constant: Callable[[float], str],
            bind: Callable[[str], str], plain: Callable[[Primitive], str | None] | None,
            idle: frozenset[Path]) -> tuple[str, bool]:
    """:func:`render_tree`'s walk: ``(source, True when the subtree has no variable)``."""
    kind = tree[0]
    if kind == "x":
        return variable(int(tree[1])), False
    if kind == "c":
        return constant(float(tree[1])), True
    kids = [_render(child, (*path, k), template, variable, constant, bind, plain, idle)
            for k, child in enumerate(tree[2])]
    if all(const for _, const in kids):  # constants only: the evaluator's own value of it
        return constant(fold_constant(tree)), True
    prim = PRIMITIVES[tree[1]]
    tpl = plain(prim) if plain is not None and path in idle else None
    wrap = tpl is not None
    tpl = tpl if wrap else template(prim)
    args = []
    for k, (src, _) in enumerate(kids):
        if tpl.count(f"{{{k}}}") > 1 and not _ATOM.match(src):
            src = bind(src)
        args.append(operand(src) if wrap else src)
    return tpl.format(*args), False


def python_literal(x: float) -> str:
    """A Python/numpy literal for a float that reads back to the same double."""
    if math.isnan(x):
        return "np.nan"
    if math.isinf(x):
        return "np.inf" if x > 0 else "(-np.inf)"
    s = repr(float(x))
    return f"({s})" if s.startswith("-") else s


def check_python_names(names: Sequence[str], function_name: str = "model") -> None:
    """Raise :class:`GepwbError` unless the model can be exported to Python.

    The function name must be a Python identifier; the feature names must be acceptable column
    names (:func:`gepwb.export.names.check_feature_names`): in the code they are replaced by
    :func:`gepwb.export.names.code_names`, so ``Speed (rpm)`` is fine.
    """
    if (not function_name.isidentifier() or keyword.iskeyword(function_name)
            or function_name in code_reserved() - {"model"} or _TEMP.match(function_name)):
        raise GepwbError(f"model name {function_name!r} is not a usable Python identifier")
    check_feature_names(names)


def link_source(formula: Formula, gene_names: Sequence[str]) -> str:
    """``((g1 + g2) + g3)``: the genes linked left to right, as the evaluator reduces them."""
    op = {"add": "+", "mul": "*"}.get(formula.linker)
    if op is None:
        raise GepwbError(f"unknown linking function {formula.linker!r}")
    src = gene_names[0]
    for g in gene_names[1:]:
        src = f"({src} {op} {g})"
    return src


def scaled_source(formula: Formula, linked: str, literal: Callable[[float], str]) -> str:
    """``intercept + slope * linked`` (terms that are exact no-ops left out)."""
    slope, intercept = float(formula.slope), float(formula.intercept)
    out = linked if slope == 1.0 else f"{literal(slope)} * {linked}"
    return out if intercept == 0.0 else f"{literal(intercept)} + {out}"


def to_python(formula: Formula, name: str = "model", *, box: Box | None = None) -> str:
    """Source of a numpy-only module defining ``name(*, <features>)`` for the formula.

    With ``box`` (the envelope's ``(lows, highs)`` per feature) every protection proven idle
    over the box is written in its plain form (``a / b``), the module says so and records the
    box in ``BOX``: the code then gives the evaluator's numbers inside the box only.
    """
    check_python_names(formula.feature_names, name)
    features = code_names(list(formula.feature_names))
    prot = find_protections(formula, box) if box is not None else None
    body, protected = _python_body(formula, features, prot)
    used = [p for p in primitives_used(formula) if p.name in protected]
    helpers = [p.py_helper for p in used if p.py_helper]  # from the records
    lines = _python_header(formula, name, features, prot)
    lines.append("")
    for h in helpers:
        lines += ["", h]
    lines += _python_function(name, features, body)
    return "\n".join(lines) + "\n"


def _python_body(formula: Formula, features: Sequence[str],
                 prot: Protections | None) -> tuple[list[str], set[str]]:
    """The model function's statements (genes, then ``_out``) and the primitives that kept
    their protected template."""
    body: list[str] = []
    counter = [0]
    protected: set[str] = set()

    def bind(src: str) -> str:
        counter[0] += 1
        tmp = f"_t{counter[0]}"
        body.append(f"{tmp} = {src}")
        return tmp

    def template(p: Primitive) -> str:
        protected.add(p.name)
        return p.py

    gene_names = []
    for i, gene in enumerate(formula.genes):
        src = render_tree(
            gene,
            template=template,
            variable=lambda j: features[j],
            constant=python_literal,
            bind=bind,
            plain=plain_python,
            idle=prot.idle if prot is not None else frozenset(),
            path=(i,),
        )
        gene_names.append(f"_g{i + 1}")
        body.append(f"_g{i + 1} = {src}")
    body.append(
        f"_out = {scaled_source(formula, link_source(formula, gene_names), python_literal)}"
    )
    return body, protected


def _python_header(formula: Formula, name: str, features: Sequence[str],
                   prot: Protections | None) -> list[str]:
    """The module's docstring, import, ``EPS``, ``FEATURES``, ``ARGUMENTS`` and ``BOX``."""
    lines = [
        '"""GEP model exported by gepwb (numpy only).',
        "",
        f"{name}({', '.join(f'{f}=...' for f in features)}) -> numpy array; arguments are",
        "arrays or scalars, broadcast together.",
        *_box_docstring(prot),
        '"""',
        "",
        "import numpy as np",
        "",
        f"EPS = {EPS!r}",
        *[f"# argument {c} is column {n!r}"
          for c, n in zip(features, formula.feature_names, strict=True) if c != n],
        "#: the columns of the data, in order (the real names; the arguments are code names)",
        "FEATURES = (" + "".join(f"{f!r}, " for f in formula.feature_names).rstrip() + ")",
        "ARGUMENTS = (" + "".join(f"{f!r}, " for f in features).rstrip() + ")",
    ]
    if prot is not None and prot.box is not None:
        pairs = ", ".join(f"{n!r}: ({python_literal(lo)}, {python_literal(hi)})" for n, lo, hi
                          in zip(formula.feature_names, *prot.box, strict=True))
        lines += ["#: the envelope (column -> (low, high)): the model is valid inside it only",
                  f"BOX = {{{pairs}}}"]
    return lines


def _python_function(name: str, features: Sequence[str], body: Sequence[str]) -> list[str]:
    """The lines of ``def name(*, <features>)``: broadcast the arguments, run ``body``."""
    kwargs = ", ".join(features)
    signature = f"def {name}(*, {kwargs}):" if features else f"def {name}():"
    lines = ["", signature, f'    """The formula; features: {", ".join(features) or "none"}."""']
    lines += [f"    {f} = np.asarray({f}, dtype=float)" for f in features]
    shapes = ", ".join(f"{f}.shape" for f in features)
    lines.append(f"    _shape = np.broadcast_shapes({shapes})")
    lines.append('    with np.errstate(all="ignore"):')
    lines += [f"        {stmt}" for stmt in body]
    lines.append("    return np.array(np.broadcast_to(_out, _shape), dtype=float)")
    return lines


def _box_docstring(prot: Protections | None) -> list[str]:
    """The docstring's lines on the envelope (wrapped at 96 columns)."""
    import textwrap

    if prot is None or prot.box is None:
        return []
    return ["", *textwrap.wrap(" ".join(prot.comment_lines()), 96)]


def load_python_model(source: str, name: str = "model") -> Callable[..., object]:
    """Execute :func:`to_python` source in a fresh namespace and return its model function."""
    namespace: dict[str, object] = {"__name__": "gepwb_exported_model"}
    exec(compile(source, "<gepwb formula.py>", "exec"), namespace)  # noqa: S102
    return namespace[name]  # type: ignore[return-value]
