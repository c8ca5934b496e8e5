"""C99 source of a GEP formula (``formula.c``), for embedded engine controllers.

The source holds ``static inline`` protected helpers (``gepwb_pdiv``, ``gepwb_pinv``,
``gepwb_pln``, ``gepwb_plog10``, with the semantics of :mod:`gepwb.engine.primitives`, each
guarded so that several exported models can share a translation unit) and
``double model(double <feature>, ...)``. Each primitive's C template comes from its record; the
order of operations is the evaluator's, so with IEEE doubles and no floating-point contraction
(``-std=c99`` or ``-ffp-contract=off``; never ``-ffast-math``) it gives the numbers of
:meth:`gepwb.engine.karva.Formula.evaluate` to within the libm's last-digit rounding.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

from gepwb.engine.karva import Formula
from gepwb.engine.primitives import EPS, Primitive, c_called_names
from gepwb.errors import GepwbError
from gepwb.export.names import check_feature_names, code_names
from gepwb.export.protections import Box, Protections, find_protections, plain_c
from gepwb.export.python_export import link_source, render_tree, scaled_source
from gepwb.export.sympy_export import primitives_used

C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary".split()
)
#: names the exporter's own C code uses; a feature cannot shadow them (the primitives' helper
#: and C library names come from the records: ``primitives.c_called_names``)
C_OWN = frozenset("INFINITY NAN GEPWB_EPS".split())
_C_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TEMP = re.compile(r"^_[gt][0-9]+$")

def c_literal(x: float) -> str:
    """A C double literal that reads back to the same double."""
    if math.isnan(x):
        return "NAN"
    if math.isinf(x):
        return "INFINITY" if x > 0 else "(-INFINITY)"
    s = repr(float(x))
    return f"({s})" if s.startswith("-") else s


def check_c_names(names: Sequence[str], function_name: str = "model") -> None:
    """Raise :class:`GepwbError` unless the model can be exported to C.

    The function name must be a C identifier that the code does not use itself; the feature
    names must be acceptable column names: in the code they are replaced by
    :func:`gepwb.export.names.code_names`.
    """
    if (not _C_IDENT.match(function_name) or function_name in C_KEYWORDS | C_OWN | c_called_names()
            or _TEMP.match(function_name)):
        raise GepwbError(f"model name {function_name!r} is not a usable C identifier")
    check_feature_names(names)


def to_c(formula: Formula, name: str = "model", *, box: Box | None = None) -> str:
    """C99 source defining ``double name(double <feature>, ...)`` for the formula.

    With ``box`` (the envelope's ``(lows, highs)`` per feature) every protection proven idle
    over the box is written in its plain form and the header comment says so: the function then
    gives the evaluator's numbers inside the box only.
    """
    check_c_names(formula.feature_names, name)
    no_c = [p.name for p in primitives_used(formula) if p.c is None]
    if no_c:
        raise GepwbError(f"no C form for the function(s) {', '.join(no_c)}")
    features = code_names(list(formula.feature_names))
    prot = find_protections(formula, box) if box is not None else None
    body, protected, used_features = _c_body(formula, features, prot)
    result = scaled_source(formula, link_source(formula, _gene_names(formula)), c_literal)
    used = [p for p in primitives_used(formula) if p.name in protected]
    params = ", ".join(f"double {f}" for f in features) or "void"
    lines = _c_header(formula, name, features, prot)
    for p in used:
        if p.c_helper:  # from the record
            guard = f"GEPWB_HELPER_{p.name.upper()}"
            lines += ["", f"#ifndef {guard}", f"#define {guard}", p.c_helper, "#endif"]
    lines += ["", f"double {name}({params});", "", f"double {name}({params})", "{"]
    lines += [f"    (void){features[j]};" for j in range(len(features)) if j not in used_features]
    lines += [f"    {stmt}" for stmt in body]
    lines += [f"    return {result};", "}"]
    return "\n".join(lines) + "\n"


def _gene_names(formula: Formula) -> list[str]:
    """``_g1``, ``_g2``, ...: the names of the genes' values in the function body."""
    return [f"_g{i + 1}" for i in range(len(formula.genes))]


def _c_body(formula: Formula, features: Sequence[str],
            prot: Protections | None) -> tuple[list[str], set[str], set[int]]:
    """The function's statements (one ``const double`` per temporary and gene), the primitives
    that kept their protected template and the features the formula reads."""
    body: list[str] = []
    counter = [0]
    protected: set[str] = set()
    used_features: set[int] = set()

    def template(p: Primitive) -> str:
        protected.add(p.name)
        return p.c

    def bind(src: str) -> str:
        counter[0] += 1
        tmp = f"_t{counter[0]}"
        body.append(f"const double {tmp} = {src};")
        return tmp

    def variable(j: int) -> str:
        used_features.add(j)
        return features[j]

    for i, gene in enumerate(formula.genes):
        src = render_tree(
            gene, template=template, variable=variable, constant=c_literal, bind=bind,
            plain=plain_c, idle=prot.idle if prot is not None else frozenset(), path=(i,),
        )
        body.append(f"const double _g{i + 1} = {src};")
    return body, protected, used_features


def _c_header(formula: Formula, name: str, features: Sequence[str],
              prot: Protections | None) -> list[str]:
    """The header comment, ``#include <math.h>`` and ``GEPWB_EPS``."""
    return [
        "/* GEP model exported by gepwb (C99).",
        f" * {name}({', '.join(features)}): the formula of the run.",
        *[f" * argument {c} is column '{n}'".replace("*/", "* /")
          for c, n in zip(features, formula.feature_names, strict=True) if c != n],
        " * Protected semantics (EPS = 1e-10): a / b is 1 and 1 / x is 1 where the divisor is",
        " * within EPS of 0; ln|x| and log10|x| are 0 where |x| <= EPS; sqrt and pow act on |x|.",
        *[f" * {ln}".replace("*/", "* /") for ln in _box_comment(prot)],
        " * Compile with -std=c99 (or -ffp-contract=off), without -ffast-math, for the numbers",
        " * of gepwb's evaluator. Link with -lm.",
        " */",
        "#include <math.h>",
        "",
        "#ifndef GEPWB_EPS",
        f"#define GEPWB_EPS {EPS!r}",
        "#endif",
    ]


def _box_comment(prot: Protections | None) -> list[str]:
    """Header comment lines on the envelope (wrapped at 96 columns)."""
    import textwrap

    if prot is None or prot.box is None:
        return []
    return textwrap.wrap(" ".join(prot.comment_lines()), 96)
