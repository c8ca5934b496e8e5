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
        raise GepwbError(f"{what} {shown!r} holds characters a column name cannot have: {chars}")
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


def latex_name(name: str) -> str:
    """LaTeX of a column name: ``speed_rpm`` -> ``\\mathrm{speed}_{\\mathrm{rpm}}``.

    The first underscore of an identifier starts the subscript (the unit, by the project's
    naming convention); later ones are printed as underscores. Single letters stay italic
    (math variables), identifiers without an underscore go through SymPy (``x0`` -> ``x_{0}``,
    ``alpha`` -> ``\\alpha``). Any other name (``Speed (rpm)``) is printed upright, escaped.
    """
    check_feature_name(name, "name")
    if not _ASCII_IDENT.match(name):
        return latex_upright(name)
    base, _, sub = name.partition("_")
    if not base:
        return latex_upright(name)
    if not sub:
        return sp.latex(sp.Symbol(name))
    base_tex = (
        sp.latex(sp.Symbol(base)) if len(base) == 1 or not base.isalpha()
        else rf"\mathrm{{{base}}}"
    )
    return rf"{base_tex}_{{\mathrm{{{latex_escape(sub)}}}}}"
