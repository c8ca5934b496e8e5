"""Reading a ``formula.txt`` text back into SymPy, safely.

``sympy.parse_expr`` evaluates Python; a formula text from a folder someone else wrote must not
run code through it. :func:`check_sympy_text` tokenises the text first and accepts only
numbers, operators, parentheses, the features' code names (:func:`gepwb.export.names.code_names`)
and SymPy's function names; :func:`parse_sympy_string` then parses it without builtins.
"""

from __future__ import annotations

from collections.abc import Sequence

import sympy as sp

from gepwb.errors import GepwbError
from gepwb.export.names import check_feature_names, code_names

#: the SymPy names a :func:`to_sympy_string` text may call
SYMPY_TEXT_NAMES = frozenset(
    "Piecewise Abs log exp sqrt sin cos tanh re im And Or Not True False nan oo zoo pi E "
    "Float Integer Rational".split()
)
_TEXT_OPS = frozenset("+ - * / ** ( ) , < > <= >= == != & | ~".split())


def check_sympy_text(text: str, allowed_names: Sequence[str]) -> None:
    """Refuse a formula text holding anything but numbers, operators, parentheses, the given
    names and SymPy's function names (:data:`SYMPY_TEXT_NAMES`): no attribute access, no
    indexing, no strings, no other names. Raises :class:`GepwbError`."""
    import io
    import tokenize

    allowed = set(allowed_names) | SYMPY_TEXT_NAMES
    skip = {tokenize.NEWLINE, tokenize.NL, tokenize.ENDMARKER, tokenize.INDENT, tokenize.DEDENT}
    try:
        tokens = list(tokenize.generate_tokens(io.StringIO(text).readline))
    except (tokenize.TokenError, SyntaxError) as exc:
        raise GepwbError(f"formula text does not parse: {exc}") from None
    for tok in tokens:
        if tok.type in skip or tok.type == tokenize.NUMBER:
            continue
        if tok.type == tokenize.NAME and tok.string in allowed:
            continue
        if tok.type == tokenize.OP and tok.string in _TEXT_OPS:
            continue
        raise GepwbError(f"formula text holds {tok.string!r}, which is not part of a formula")


def parse_sympy_string(text: str, feature_names: Sequence[str]) -> sp.Expr:
    """Read a :func:`to_sympy_string` text back, with the features as plain Symbols.

    The text is checked first (:func:`check_sympy_text`): only numbers, operators, the
    features' code names and SymPy's function names may occur, so an untrusted text cannot
    run code through the parser. The Symbols carry the real feature names.
    """
    from sympy.parsing.sympy_parser import parse_expr

    names = check_feature_names(list(feature_names))
    codes = code_names(names)
    check_sympy_text(text, codes)
    local = {c: sp.Symbol(n) for n, c in zip(names, codes, strict=True)}
    known = {n: getattr(sp, n) for n in SYMPY_TEXT_NAMES if hasattr(sp, n)}
    known.update(True_=sp.true, Symbol=sp.Symbol, Integer=sp.Integer, Float=sp.Float,
                 Rational=sp.Rational)
    return parse_expr(text, local_dict=local, global_dict={"__builtins__": {}, **known})
