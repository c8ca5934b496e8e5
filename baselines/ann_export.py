"""Floor 2: closed-form export of a :class:`baselines.ann.SteadyANN`, as in thesis §8.2.1.3.

The thesis "opens the black box" by writing the trained network as explicit formulas::

    T = s_y * logsig(W),   W = sum_j w2_j * logsig(U_j) + b2,   U_j = sum_k a_jk x_k + c_j

with the input normalisation folded into the U_j (its coefficients multiply raw SA, TP and N).
:func:`sympy_expr`, :func:`latex`, :func:`to_python` and :func:`to_text` write the same form for
any fitted network, de/normalisation included; :func:`to_python` gives numpy-only source of
``def model(*, <features>)`` that reproduces ``predict`` to round-off.

:func:`thesis_printed_torque` and :func:`thesis_printed_bsfc` evaluate the formulas exactly as
printed. They show two faults: the torque formula is 30 * logsig(.), so T < 30 Nm everywhere,
while Table 8.1 gives 40.7-92.8 Nm; and the BSFC formula uses U_12, which is not printed.
"""

from __future__ import annotations

import keyword
from collections.abc import Sequence

import numpy as np
import sympy

from gepwb.errors import GepwbError, ModelError, check_is_fitted
from gepwb.thesis import (  # the printed weights, §8.2.1.3
    THESIS_BSFC_B2,
    THESIS_BSFC_SCALE,
    THESIS_BSFC_U,
    THESIS_BSFC_W2,
    THESIS_TORQUE_B2,
    THESIS_TORQUE_SCALE,
    THESIS_TORQUE_U,
    THESIS_TORQUE_W2,
)


def _check_names(model, feature_names: Sequence[str]) -> list[str]:
    names = [str(n) for n in feature_names]
    check_is_fitted(model, "weights_")
    if len(names) != model.n_features_in_:
        raise GepwbError(
            f"{len(names)} feature names for a network of {model.n_features_in_} inputs"
        )
    for n in names:
        if not n.isidentifier() or keyword.iskeyword(n):
            raise GepwbError(f"feature name {n!r} is not a valid Python identifier")
    if len(set(names)) != len(names):
        raise GepwbError(f"duplicate feature names in {names}")
    return names


def raw_coefficients(model) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
    """Fold the input scaling into the first layer: U = A @ x + c on raw inputs.

    Returns (A (h, n), c (h,), w2 (h,), b2, y_scale, y_shift) with
    y = y_shift + y_scale * logsig(w2 @ logsig(A @ x + c) + b2).
    """
    A = np.asarray(model.W1_, dtype=float) / np.asarray(model.x_scale_, dtype=float)[None, :]
    c = np.asarray(model.b1_, dtype=float) - A @ np.asarray(model.x_shift_, dtype=float)
    w2 = np.asarray(model.W2_, dtype=float)
    return A, c, w2, float(model.b2_), float(model.y_scale_), float(model.y_shift_)


def _logsig(u):
    return 1 / (1 + sympy.exp(-u))


def sympy_expr(model, feature_names: Sequence[str]) -> sympy.Expr:
    """The network as one SymPy expression in the feature names (de/normalisation included)."""
    names = _check_names(model, feature_names)
    xs = [sympy.Symbol(n) for n in names]
    A, c, w2, b2, ys, y0 = raw_coefficients(model)
    W = sympy.Float(b2)
    for j in range(A.shape[0]):
        U = sum((sympy.Float(A[j, k]) * xs[k] for k in range(len(xs))), sympy.Float(c[j]))
        W += sympy.Float(w2[j]) * _logsig(U)
    expr = sympy.Float(ys) * _logsig(W)
    return expr + sympy.Float(y0) if y0 != 0 else expr


def to_text(model, feature_names: Sequence[str]) -> str:
    """A SymPy-parsable string of :func:`sympy_expr` with full float precision."""
    return sympy.sstr(sympy_expr(model, feature_names), full_prec=True)


def _r(x: float) -> str:
    """Round-trip repr of a float as plain Python source."""
    return repr(float(x))


def _tex_name(name: str) -> str:
    return "\\mathit{" + name.replace("_", "\\_") + "}"


def _num(x: float, digits: int) -> str:
    text = f"{x:.{digits}g}"
    if "e" in text:
        mant, exp = text.split("e")
        text = f"{mant} \\times 10^{{{int(exp)}}}"
    return text


def _signed(x: float, digits: int) -> str:
    return ("- " if x < 0 else "+ ") + _num(abs(x), digits)


def latex(model, feature_names: Sequence[str], target: str = "y", digits: int = 6) -> str:
    """The §8.2.1.3 layout in LaTeX: y = s logsig(W), W = sum w_j logsig(U_j) + b, U_j = ..."""
    names = _check_names(model, feature_names)
    A, c, w2, b2, ys, y0 = raw_coefficients(model)
    tex_names = [_tex_name(n) for n in names]
    tgt = _tex_name(target)
    head = f"{tgt} &= {_num(ys, digits)} \\left(\\frac{{1}}{{1 + e^{{-W}}}}\\right)"
    if y0 != 0:
        head += f" {_signed(y0, digits)}"
    terms = [
        f"{_signed(w2[j], digits)} \\left(\\frac{{1}}{{1 + e^{{-U_{{{j + 1}}}}}}}\\right)"
        for j in range(A.shape[0])
    ]
    terms[0] = terms[0].removeprefix("+ ")
    lines = [
        "\\begin{aligned}",
        head + " \\\\",
        "W &= " + " ".join(terms) + f" {_signed(b2, digits)} \\\\",
    ]
    for j in range(A.shape[0]):
        parts = [f"{_signed(A[j, k], digits)} {tex_names[k]}" for k in range(len(names))]
        parts[0] = parts[0].removeprefix("+ ")
        lines.append(f"U_{{{j + 1}}} &= " + " ".join(parts) + f" {_signed(c[j], digits)} \\\\")
    lines.append("\\end{aligned}")
    return "\n".join(lines) + "\n"


def to_python(model, feature_names: Sequence[str], target: str = "y") -> str:
    """numpy-only source of ``def model(*, <features>)`` returning an array of ``target``."""
    names = _check_names(model, feature_names)
    A, c, w2, b2, ys, y0 = raw_coefficients(model)
    args = ", ".join(names)
    out = [
        f'"""Closed form of a {len(names)}-{A.shape[0]}-1 logsig network (thesis §8.2.1.3)',
        f"predicting {target} from {args}. Generated by gepwb; numpy only.",
        '"""',
        "",
        "import numpy as np",
        "",
        "",
        f"def model(*, {args}):",
        f'    """{target} = {_r(ys)} * logsig(W) + {_r(y0)}."""',
    ]
    for n in names:
        out.append(f"    {n} = np.asarray({n}, dtype=float)")
    out.append("    with np.errstate(over='ignore'):")
    for j in range(A.shape[0]):
        terms = " + ".join(f"({_r(A[j, k])}) * {names[k]}" for k in range(len(names)))
        out.append(f"        U{j + 1} = {terms} + ({_r(c[j])})")
    for j in range(A.shape[0]):
        out.append(f"        H{j + 1} = 1.0 / (1.0 + np.exp(-U{j + 1}))")
    wterms = " + ".join(f"({_r(w2[j])}) * H{j + 1}" for j in range(A.shape[0]))
    out.append(f"        W = {wterms} + ({_r(b2)})")
    out.append(f"        return ({_r(ys)}) / (1.0 + np.exp(-W)) + ({_r(y0)})")
    return "\n".join(out) + "\n"


def load_python(source: str):
    """Execute generated source in a fresh namespace and return its ``model`` function."""
    namespace: dict = {}
    exec(compile(source, "<gepwb ann formula>", "exec"), namespace)  # noqa: S102
    return namespace["model"]


# ----------------------------------------------------------------------------- thesis §8.2.1.3
# The printed coefficients (THESIS_TORQUE_*, THESIS_BSFC_*) live in gepwb.thesis.


def _sig(u: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-u))


def _printed_w(rows, w2, b2, sa, tp, n, logsig_u: dict[int, np.ndarray] | None = None):
    sa, tp, n = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (sa, tp, n)))
    W = np.full(sa.shape, float(b2))
    for j, wj in enumerate(w2, start=1):
        if j in rows:
            a_sa, a_tp, a_n, c = rows[j]
            W = W + wj * _sig(a_sa * sa + a_tp * tp + a_n * n + c)
        else:
            W = W + wj * logsig_u[j]
    return W


def thesis_printed_torque(sa, tp, n, scale: float = THESIS_TORQUE_SCALE) -> np.ndarray:
    """T (Nm) from the §8.2.1.3 torque formula as printed (``scale`` = its leading 30)."""
    rows = dict(enumerate(THESIS_TORQUE_U, start=1))
    return scale * _sig(_printed_w(rows, THESIS_TORQUE_W2, THESIS_TORQUE_B2, sa, tp, n))


def thesis_printed_bsfc(sa, tp, n, logsig_u12=None) -> np.ndarray:
    """BSFC (g/kWh) from the §8.2.1.3 formula; ``logsig_u12`` must supply the missing term.

    The printed W uses logsig(U_12) but U_12 is not printed, so without it the formula cannot
    be evaluated (ModelError). Since logsig(U_12) lies in (0, 1), passing 0 and 1 brackets
    every value the true formula could give.
    """
    if logsig_u12 is None:
        raise ModelError("the thesis's BSFC formula uses U12, which it does not print")
    s = np.asarray(logsig_u12, dtype=float)
    if np.any((s < 0) | (s > 1)):
        raise GepwbError("logsig(U12) must lie in [0, 1]")
    W = _printed_w(THESIS_BSFC_U, THESIS_BSFC_W2, THESIS_BSFC_B2, sa, tp, n, {12: s})
    return THESIS_BSFC_SCALE * _sig(W)
