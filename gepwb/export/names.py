"""Feature names in exports: validated, mapped to safe code identifiers, escaped for LaTeX.

A column name is what the user's CSV header says (``Speed (rpm)``, ``torque_nm``). Every
exporter goes through this module:

- :func:`check_feature_names` is the one validation, applied when a formula is built for export
  and when ``formula.json`` is loaded: non-empty, at most 200 characters, letters, digits,
  spaces and the punctuation of units (``_ - . , : ( ) [ ] / % # + * ^ ° µ ² ³``...), never
  quotes, backslashes, back-ticks, ``$``, braces or control characters;
- :func:`code_names` maps the names to identifiers that are valid and unreserved in Python, C
  and SymPy's parser (``Speed (rpm)`` -> ``Speed_rpm``; a name that already is one is kept), so
  no name is ever pasted into generated code;
- :func:`latex_name` prints the real name in LaTeX, escaped.
"""

from __future__ import annotations

import keyword
import re
import unicodedata
from collections.abc import Sequence

import sympy as sp

from gepwb.errors import GepwbError

MAX_NAME_LENGTH = 200
#: the character rule of column names, as the refusal states it (and the README)
NAME_RULE = ("a column name holds letters, digits, spaces and _ - . , : ; ( ) [ ] / % # + * ^ "
             "° µ ² ³ · = < > @ & | ! ? ~ only: no quotes, backslashes, back-ticks, $, braces, "
             "control characters, emoji or other symbols")
_ALLOWED = re.compile(r"^[\w .,:;()\[\]/%#+*^°µ²³·=<>@&|!?~-]+$")
_FORBIDDEN = set("'\"\\`${}")
_ASCII_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TEMP = re.compile(r"^_[gt][0-9]+$")
#: names the exporters' own code uses (temporaries aside); the primitives' helpers and the C
#: library functions their templates call come from the records (:func:`code_reserved`)
CODE_RESERVED = frozenset(
    "np EPS _out _shape model "
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while _Bool _Complex _Imaginary "
    "INFINITY NAN GEPWB_EPS".split()
)


def code_reserved() -> frozenset[str]:
    """Every name the generated Python and C code uses: the exporters' own and those the
    registered primitives' templates and helpers define or call."""
    from gepwb.engine.primitives import c_called_names, python_reserved_names

    return CODE_RESERVED | python_reserved_names() | c_called_names()


def check_feature_name(name: object, what: str = "feature name") -> str:
    """Return ``name`` if it is an acceptable column name, else raise :class:`GepwbError`."""
    if not isinstance(name, str):
        raise GepwbError(f"{what} {name!r} is not a string")
    shown = name if len(name) <= 60 else name[:57] + "..."
    if not name.strip():
        raise GepwbError(f"{what} {shown!r} is empty")
    if len(name) > MAX_NAME_LENGTH:
        raise GepwbError(f"{what} {shown!r} is longer than {MAX_NAME_LENGTH} characters")
    bad = sorted({ch for ch in name if ch in _FORBIDDEN
                  or unicodedata.category(ch).startswith("C")})
    if bad or not _ALLOWED.match(name):
        bad = bad or sorted({ch for ch in name if not _ALLOWED.match(ch)})
        chars = " ".join(repr(ch) for ch in bad)
        raise GepwbError(f"{what} {shown!r} holds characters a column name cannot have: {chars} "
                         f"({NAME_RULE})")
    return name


def check_feature_names(names: Sequence[object], what: str = "feature name") -> list[str]:
    """Validate every name (:func:`check_feature_name`) and their uniqueness."""
    out = [check_feature_name(n, what) for n in names]
    if len(set(out)) != len(out):
        dup = sorted({n for n in out if out.count(n) > 1})
        raise GepwbError(f"{what}s are not unique: {', '.join(dup)}")
    return out


def usable_identifier(name: str) -> bool:
    """True when ``name`` can stand for itself in the Python, C and SymPy exports."""
    return bool(_ASCII_IDENT.match(name)) and not (
        keyword.iskeyword(name) or name in code_reserved() or _TEMP.match(name))


def _sanitise(name: str) -> str:
    ascii_text = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode()
    s = re.sub(r"[^A-Za-z0-9_]+", "_", ascii_text).strip("_") or "x"
    return "x_" + s if s[0].isdigit() else s


def code_names(names: Sequence[str]) -> list[str]:
    """Identifiers for ``names`` in generated code: unchanged when usable, else sanitised.

    Deterministic, one-to-one and never a reserved word: names that are usable keep themselves;
    the others become ASCII identifiers (``Speed (rpm)`` -> ``Speed_rpm``, ``lambda`` ->
    ``lambda_``), with ``_2``, ``_3`` ... appended on a clash.
    """
    check_feature_names(names)
    taken = {n for n in names if usable_identifier(n)}
    out = []
    for name in names:
        if usable_identifier(name):
            out.append(name)
            continue
        base = _sanitise(name)
        while not usable_identifier(base):
            base += "_"
        cand, k = base, 2
        while cand in taken:
            cand, k = f"{base}_{k}", k + 1
        taken.add(cand)
        out.append(cand)
    return out


_LATEX_SPECIAL = {
    "_": r"\_", "%": r"\%", "^": r"\hat{}", "~": r"\sim{}", " ": r"\ ", "|": r"\vert{}",
}
#: escaped outside ``\mathrm`` (matplotlib's mathtext refuses them inside)
_LATEX_OUTSIDE = {"#": r"\#", "&": r"\&"}


def latex_escape(text: str) -> str:
    r"""Text for inside ``\mathrm{...}``: LaTeX's special characters escaped, spaces kept."""
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def latex_upright(text: str) -> str:
    r"""``\mathrm{...}`` of any text, escaped; ``#`` and ``&`` stand between the runs."""
    parts, run = [], ""
    for ch in text:
        if ch in _LATEX_OUTSIDE:
            if run:
                parts.append(rf"\mathrm{{{latex_escape(run)}}}")
                run = ""
            parts.append(_LATEX_OUTSIDE[ch])
        else:
            run += ch
    if run:
        parts.append(rf"\mathrm{{{latex_escape(run)}}}")
    return "".join(parts)


_GREEK = frozenset(
    "alpha beta gamma delta epsilon zeta eta theta iota kappa lambda mu nu xi omicron pi rho "
    "sigma tau upsilon phi chi psi omega".split()
)
_MATH_SYMBOL = re.compile(r"^([A-Za-z]|[A-Za-z]+(?=[0-9]*$))([0-9]*)$")


def _math_base(base: str) -> str | None:
    """LaTeX of a one-letter or Greek base (``x``, ``\\alpha``, ``\\Omega``), else None."""
    if len(base) == 1 and base.isalpha():
        return base
    if base in _GREEK or (base[0].isupper() and base[1:].islower() and base.lower() in _GREEK):
        return sp.latex(sp.Symbol(base))
    return None


def latex_name(name: str) -> str:
    """LaTeX of a column name, printed whole: ``speed_rpm`` -> ``\\mathrm{speed\\_rpm}``.

    Names that read as mathematical symbols keep the mathematical form: a single letter stays
    italic (``x``), a Greek name is its letter (``alpha`` -> ``\\alpha``), a letter or Greek
    name with trailing digits or one short subscript gets it as a subscript (``x1`` ->
    ``x_{1}``, ``T_in`` -> ``T_{\\mathrm{in}}``). Every other name (``spark_advance_deg``,
    ``torque``, ``Speed (rpm)``) is printed upright as one word, escaped, so snake_case is never
    read as nested subscripts.
    """
    check_feature_name(name, "name")
    if not _ASCII_IDENT.match(name):
        return latex_upright(name)
    base, sep, sub = name.partition("_")
    m = _MATH_SYMBOL.match(base)
    head = _math_base(m.group(1)) if m else None
    if head is not None and not sep:
        return head + (f"_{{{m.group(2)}}}" if m.group(2) else "")
    if head is not None and not m.group(2) and sub.isalnum() and len(sub) <= 3:
        sub_tex = sub if sub.isdigit() or len(sub) == 1 else rf"\mathrm{{{sub}}}"
        return f"{head}_{{{sub_tex}}}"
    return latex_upright(name)
