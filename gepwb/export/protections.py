"""Protections that the envelope proves idle, and the plain forms that replace them in exports.

The evaluator protects division, the inverse and the logarithms (``a / b`` is 1 where
``|b| <= 1e-10``, ...; each record's ``guarded_arg`` names the argument that triggers it).
Printed as they are, the protections make a formula a nest of ``Piecewise``. Over the envelope's
box (the training inputs' bounding box, or the user's ``--bounds``: ``envelope.json``), interval
arithmetic bounds every node (the records' interval functions of :mod:`gepwb.engine.intervals`
under the envelope's pole rule, :func:`gepwb.engine.envelope.apply_interval`; Keijzer 2003).
Where the interval of a node's guarded argument is finite and stays above ``1e-10`` in magnitude,
the protection can never trigger inside the box, so the plain form (``a / b``) gives exactly the
evaluator's numbers there, and the exports print it instead: node by node, keeping every other
protection. The exported formula is then documented as valid inside the box only.

The plain Python and C forms of a guarded primitive are printed from its record's plain SymPy
form (``sympy_plain``) by SymPy's own NumPy and C99 printers; a primitive they cannot print
keeps its protection.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.precedence import PRECEDENCE

from gepwb.engine.karva import Formula, Tree
from gepwb.engine.primitives import EPS, PRIMITIVES, Primitive, guarded_args, registry_version
from gepwb.errors import GepwbError

#: a node of a formula: (gene index, child index, child index, ...)
Path = tuple[int, ...]
Box = tuple[Sequence[float], Sequence[float]]
_ATOM = re.compile(r"^(?:[A-Za-z_][A-Za-z0-9_.]*|[0-9][0-9.eE+\-]*)$")
_CALLEE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*$")


@dataclass(frozen=True)
class Protections:
    """The protected nodes of a formula and which of them are proven idle over ``box``."""

    feature_names: tuple[str, ...]
    box: tuple[tuple[float, ...], tuple[float, ...]] | None
    sites: tuple[tuple[Path, str, bool], ...]  # (node, primitive, idle over the box)

    @property
    def idle(self) -> frozenset[Path]:
        """The nodes whose protection never triggers in the box (printed plain)."""
        return frozenset(p for p, _, idle in self.sites if idle)

    @property
    def n_total(self) -> int:
        return len(self.sites)

    @property
    def n_idle(self) -> int:
        return sum(1 for _, _, idle in self.sites if idle)

    def kept(self) -> list[str]:
        """The primitives whose protection stays, one entry per node."""
        return [name for _, name, idle in self.sites if not idle]

    def note(self) -> str:
        """One sentence: ``3 of 4 protections proven idle over the box and dropped``."""
        if self.box is None:
            return f"{self.n_total} protection(s) kept (no envelope box given)"
        if self.n_total == 0:
            return "no protected function in the formula"
        kept = self.kept()
        tail = "" if not kept else f"; kept: {', '.join(sorted(set(kept)))} (can trigger)"
        return (f"{self.n_idle} of {self.n_total} protection{'s' if self.n_total > 1 else ''} "
                f"proven idle over the box and dropped{tail}")

    def box_text(self) -> str:
        """``speed_rpm in [1500, 3500], ...`` (empty without a box)."""
        if self.box is None:
            return ""
        return ", ".join(f"{n} in [{_short(lo)}, {_short(hi)}]" for n, lo, hi in
                         zip(self.feature_names, self.box[0], self.box[1], strict=True))

    def record(self) -> dict[str, object]:
        """For ``envelope.json``: the counts and the primitives kept."""
        return {"protections": self.n_total, "dropped_protections": self.n_idle,
                "kept_protections": self.kept()}

    def comment_lines(self) -> list[str]:
        """Plain-text lines (no comment marker) for formula.py, formula.c and formula.tex."""
        if self.box is None:
            return []
        lines = [f"Valid inside the box {self.box_text()} only (envelope.json)."]
        if self.n_total:
            lines.append(f"{self.note()}: interval arithmetic shows that the guarded "
                         "argument (divisor, logarithm's argument) is never within 1e-10 of 0 "
                         "there, so the plain form gives gepwb's numbers; outside the box it "
                         "may not.")
        return lines


def _short(v: float) -> str:
    """The shortest round-trip text of ``v`` (``1500`` for 1500.0)."""
    text = repr(float(v))
    return text[:-2] if text.endswith(".0") else text


def check_box(box: Box, feature_names: Sequence[str]) -> tuple[tuple[float, ...],
                                                                tuple[float, ...]]:
    """``(lo, hi)`` as float tuples, one pair per feature, finite with lo <= hi."""
    try:
        lo = tuple(float(v) for v in box[0])
        hi = tuple(float(v) for v in box[1])
    except (TypeError, ValueError, IndexError):
        raise GepwbError("the envelope box must be (lows, highs) of numbers") from None
    if len(lo) != len(feature_names) or len(hi) != len(feature_names):
        raise GepwbError(f"the envelope box needs one (low, high) per feature "
                         f"({len(feature_names)}), got {len(lo)}")
    if not all(math.isfinite(a) and math.isfinite(b) and a <= b
               for a, b in zip(lo, hi, strict=True)):
        raise GepwbError("the envelope box must have finite bounds with low <= high")
    return lo, hi


def box_from_record(record: Mapping[str, object], feature_names: Sequence[str]) -> tuple[
        tuple[float, ...], tuple[float, ...]]:
    """The box of an ``envelope.json`` record (``{"box": {name: [lo, hi], ...}}``), validated
    against the formula's feature names."""
    box = record.get("box") if isinstance(record, Mapping) else None
    if not isinstance(box, Mapping) or sorted(box) != sorted(feature_names):
        raise GepwbError("envelope.json: its box does not name the formula's features")
    pairs = [box[n] for n in feature_names]
    if not all(isinstance(p, list) and len(p) == 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in p) for p in pairs):
        raise GepwbError("envelope.json: each box entry must be [low, high] numbers")
    return check_box(([p[0] for p in pairs], [p[1] for p in pairs]), feature_names)


def _interval(tree: Tree, path: Path, lo: np.ndarray, hi: np.ndarray,
              sites: list[tuple[Path, str, bool]]) -> tuple[np.ndarray, np.ndarray]:
    from gepwb.engine.envelope import apply_interval

    if tree[0] == "x":
        return np.array([lo[tree[1]]]), np.array([hi[tree[1]]])
    if tree[0] == "c":
        v = float(tree[1])
        return np.array([v]), np.array([v])
    args = [_interval(c, (*path, k), lo, hi, sites) for k, c in enumerate(tree[2])]
    k = guarded_args().get(tree[1])
    if k is not None:
        glo, ghi = float(args[k][0][0]), float(args[k][1][0])
        finite = math.isfinite(glo) and math.isfinite(ghi)
        idle = finite and (glo > EPS or ghi < -EPS)
        sites.append((path, tree[1], idle))
    return apply_interval(tree[1], args)


def find_protections(formula: Formula, box: Box | None = None) -> Protections:
    """Every protected node of ``formula`` (preorder, gene by gene) and whether the envelope
    ``box`` (``(lows, highs)`` per feature) proves it idle. Without a box none is idle."""
    names = tuple(formula.feature_names)
    sites: list[tuple[Path, str, bool]] = []
    if box is None:
        def walk(t: Tree, path: Path) -> None:
            if t[0] == "f":
                if t[1] in guarded_args():
                    sites.append((path, t[1], False))
                for k, c in enumerate(t[2]):
                    walk(c, (*path, k))

        for g, gene in enumerate(formula.genes):
            walk(gene, (g,))
        return Protections(names, None, tuple(sorted(sites)))
    lo, hi = check_box(box, names)
    return _over_box(formula, lo, hi, registry_version())


@lru_cache(maxsize=8)
def _over_box(formula: Formula, lo: tuple[float, ...], hi: tuple[float, ...],
              version: int) -> Protections:
    """:func:`find_protections` over a checked box, remembered for one registry ``version``
    (every export of a run asks for the same formula and box)."""
    sites: list[tuple[Path, str, bool]] = []
    with np.errstate(all="ignore"):
        for g, gene in enumerate(formula.genes):
            _interval(gene, (g,), np.asarray(lo), np.asarray(hi), sites)
    return Protections(tuple(formula.feature_names), (lo, hi), tuple(sorted(sites)))


# ----------------------------------------------------------------------------- plain sources


def _placeholders(prim: Primitive) -> list[sp.Symbol]:
    return [sp.Symbol(f"gepwbarg{k}x", real=True) for k in range(prim.arity)]


def _as_template(src: str, prim: Primitive) -> str:
    src = src.replace("{", "{{").replace("}", "}}")
    for k in range(prim.arity):
        src = src.replace(f"gepwbarg{k}x", f"{{{k}}}")
    return src if _enclosed(src) else f"({src})"


def _enclosed(src: str) -> bool:
    """True when ``src`` is one operand: a name or number, ``(...)`` or a call ``f(...)``
    whose first parenthesis closes at the end."""
    if _ATOM.match(src):
        return True
    start = src.find("(")
    if start < 0 or not src.endswith(")") or (start and not _CALLEE.match(src[:start])):
        return False
    depth = 0
    for i, ch in enumerate(src[start:], start):
        depth += ch == "("
        depth -= ch == ")"
        if depth == 0:
            return i == len(src) - 1
    return False


def _log10(expr: sp.Expr) -> sp.Expr:
    """``log(u) / log(10)`` (how SymPy holds ``log(u, 10)``) as ``log10(u)``, which both
    printers know (numpy.log10, C99 log10): the evaluator's own operation."""
    from sympy.codegen.cfunctions import log10

    inv10 = 1 / sp.log(10)

    def is_log10(e: sp.Basic) -> bool:
        return (isinstance(e, sp.Mul) and len(e.args) == 2 and inv10 in e.args
                and any(isinstance(a, sp.log) for a in e.args))

    def to_log10(e: sp.Mul) -> sp.Expr:
        return log10(next(a for a in e.args if isinstance(a, sp.log)).args[0])

    return expr.replace(is_log10, to_log10)


class _PlainNumPy(NumPyPrinter):
    """NumPy printing, with ``1 / x`` as a division (the evaluator's operation)."""

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        if expr.exp == -1:
            return f"1.0 / {self.parenthesize(expr.base, PRECEDENCE['Pow'])}"
        return super()._print_Pow(expr, rational=rational)


@lru_cache(maxsize=64)
def _plain_python(prim: Primitive) -> str | None:
    try:
        expr = _log10(prim.sympy_plain(*_placeholders(prim)))
        printer = _PlainNumPy()
        src = printer.doprint(expr)
    except Exception:  # a user's form SymPy cannot print: the protection stays
        return None
    if set(printer.module_imports) - {"numpy"} or "gepwbarg" not in src:
        return None
    return _as_template(src.replace("numpy.", "np."), prim)


@lru_cache(maxsize=64)
def _plain_c(prim: Primitive) -> str | None:
    try:
        expr = _log10(prim.sympy_plain(*_placeholders(prim)))
        printer = C99CodePrinter({"math_macros": {}, "strict": True})
        src = printer.doprint(expr)
    except Exception:
        return None
    if printer._not_supported or "gepwbarg" not in src:
        return None
    return _as_template(src, prim)


def plain_python(prim: Primitive) -> str | None:
    """numpy template (``{0}``, ``{1}``) of ``prim``'s unprotected form, or None."""
    return _plain_python(prim) if prim.guarded_arg is not None else None


def plain_c(prim: Primitive) -> str | None:
    """C99 template of ``prim``'s unprotected form, or None."""
    return _plain_c(prim) if prim.guarded_arg is not None else None


def operand(src: str) -> str:
    """``src`` parenthesised unless it already is one operand (for the plain templates)."""
    return src if _enclosed(src) else f"({src})"


def primitive_at(formula: Formula, path: Path) -> Primitive:
    """The primitive of the node ``path`` (gene, child, child, ...)."""
    t = formula.genes[path[0]]
    for k in path[1:]:
        t = t[2][k]
    return PRIMITIVES[t[1]]
