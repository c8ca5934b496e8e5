"""Exports are safe and faithful.

Safe: feature names are validated when ``formula.json`` is loaded, code exports use safe code
names, the SymPy text parser refuses anything but a formula, LaTeX escapes names. Faithful: the
printed (rounded) ``formula.tex`` expression, read back by an independent little LaTeX reader
below, matches the exact formula to 1e-6 of the target's range on the training rows, on the
issue's own example (``--functions +,-,*,/,sin,sq --seed 2`` on y = 3 x1^2 + sin x2).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from trees import C_, F_, X_

from gepwb.cli.main import main
from gepwb.engine.karva import Formula
from gepwb.errors import GepwbError
from gepwb.export import formula_from_json, formula_to_json, to_c, to_latex, to_python
from gepwb.export.latex_export import latex_expression_line
from gepwb.export.names import code_names, latex_name
from gepwb.export.sympy_export import parse_sympy_string, to_sympy_string

# ----------------------------------------------------------------------------- a LaTeX reader

_TOKEN = re.compile(r"@\d+@|\\left\(|\\right\)|\\left\||\\right\||\\[A-Za-z]+|\\[ ,;!]"
                    r"|\d+\.?\d*|[A-Za-z]|[{}()+\-^|]|\s+")


def read_latex(text: str, symbols: dict[str, np.ndarray]) -> np.ndarray:
    """Evaluate the subset of LaTeX that sympy.latex prints for plain GEP formulas.

    ``symbols`` maps each variable's LaTeX (``x_{1}``) to its values. Juxtaposition and
    ``\\cdot`` multiply (so ``1.5 \\cdot 10^{8}`` is just arithmetic).
    """
    names = sorted(symbols, key=len, reverse=True)
    for k, name in enumerate(names):
        text = text.replace(name, f"@{k}@")
    toks = [t for t in _TOKEN.findall(text) if t.strip() and t not in ("\\ ", "\\,", "\\;")]
    assert "".join(toks) == re.sub(r"\s+|\\[ ,;!]", "", text), "unknown LaTeX"
    pos = 0

    def peek() -> str | None:
        return toks[pos] if pos < len(toks) else None

    def take(expected: str | None = None) -> str:
        nonlocal pos
        tok = toks[pos]
        assert expected is None or tok == expected, (tok, expected, toks[pos:pos + 5])
        pos += 1
        return tok

    def group() -> np.ndarray:
        take("{")
        v = expr()
        take("}")
        return v

    def expr() -> np.ndarray:
        v = term()
        while peek() in ("+", "-"):
            v = v + term() if take() == "+" else v - term()
        return v

    def term() -> np.ndarray:
        sign = -1.0 if peek() == "-" and take() else 1.0
        v = factor()
        while peek() not in (None, "+", "-", "}", "\\right)", "\\right|"):
            if peek() == "\\cdot":
                take()
            v = v * factor()
        return sign * v

    def factor() -> np.ndarray:
        v = base()
        if peek() == "^":
            take()
            v = np.power(v, group() if peek() == "{" else float(take()))
        return v

    funcs = {"\\sin": np.sin, "\\cos": np.cos, "\\tanh": np.tanh, "\\log": np.log,
             "\\exp": np.exp}

    def base() -> np.ndarray:
        tok = take()
        if tok.startswith("@"):
            return np.asarray(symbols[names[int(tok[1:-1])]], dtype=float)
        if tok[0].isdigit():
            return np.asarray(float(tok))
        if tok == "\\left(":
            v = expr()
            take("\\right)")
            return v
        if tok == "\\left|":
            v = expr()
            take("\\right|")
            return np.abs(v)
        if tok == "{":
            v = expr()
            take("}")
            return v
        if tok == "\\frac":
            return group() / group()
        if tok == "\\sqrt":
            return np.sqrt(group())
        if tok == "e" and peek() == "^":
            take()
            return np.exp(group())
        if tok in funcs:
            power = None
            if peek() == "^":
                take()
                power = group()
            v = funcs[tok](group() if peek() == "{" else base())
            return v if power is None else np.power(v, power)
        raise AssertionError(f"unexpected LaTeX token {tok!r}")

    with np.errstate(all="ignore"):
        out = expr()
    assert pos == len(toks), toks[pos:]
    return out


def test_the_latex_reader_reads_what_it_should() -> None:
    x = np.array([1.0, 2.0])
    v = read_latex(r"-3.0 \cdot 10^{2} + \frac{x_{1}^{2}}{2} + 2 \sin{\left(x_{1} \right)}",
                   {"x_{1}": x})
    np.testing.assert_allclose(v, -300 + x**2 / 2 + 2 * np.sin(x))


# ----------------------------------------------------------------------------- faithful


def test_cancelling_constants_are_combined_before_rounding() -> None:
    # the issue's shape: intercept ~ -slope * c, so 6-digit rounding of each is off by ~100
    f = Formula((F_("mul", C_(3.0), F_("sq", X_(0))), F_("sin", X_(1)), C_(3.598341234e8)),
                "add", ("x1", "x2"), intercept=-0.854971234 * 3.598341234e8 + 0.5,
                slope=0.854971234)
    rng = np.random.default_rng(0)
    X = rng.uniform(-3, 3, (60, 2))
    exact = f.evaluate(X)
    symbols = {"x_{1}": X[:, 0], "x_{2}": X[:, 1]}
    naive = read_latex(latex_expression_line(to_latex(f)), symbols)
    assert np.max(np.abs(naive - exact)) > 1.0  # the bug: rounding after the fact
    tex = to_latex(f, target="y", X=X)
    printed = read_latex(latex_expression_line(tex).split(" = ", 1)[1], symbols)
    assert np.max(np.abs(printed - exact)) <= 1e-6 * np.ptp(exact)
    assert "e8" not in tex and "10^{8}" not in latex_expression_line(tex)


def test_formula_tex_of_the_issues_example_is_faithful(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    x1, x2 = rng.uniform(-3, 3, 80), rng.uniform(-3, 3, 80)
    y = 3 * x1**2 + np.sin(x2)
    data = tmp_path / "sq.csv"
    data.write_text("x1,x2,y\n" + "".join(
        f"{a!r},{b!r},{c!r}\n" for a, b, c in np.column_stack([x1, x2, y]).tolist()))
    out = tmp_path / "run"
    assert main(["evolve", "--data", str(data), "--target", "y", "--features", "x1,x2",
                 "--functions", "+,-,*,/,sin,sq", "--seed", "2", "--generations", "200",
                 "--evaluator", "numpy", "--no-progress", "--out", str(out)]) == 0
    formula = formula_from_json((out / "formula.json").read_text())
    X = np.column_stack([x1, x2])
    exact = formula.evaluate(X)
    line = latex_expression_line((out / "formula.tex").read_text())
    lhs, rhs = line.split(" = ", 1)
    assert lhs == "y"
    printed = read_latex(rhs, {"x_{1}": x1, "x_{2}": x2})
    assert np.max(np.abs(printed - exact)) <= 1e-6 * np.ptp(y)


# ----------------------------------------------------------------------------- safe names


def _json_with_names(names: list) -> str:
    f = Formula((F_("add", X_(0), X_(1)),), "add", ("a", "b"), 0.0, 1.0)
    obj = json.loads(formula_to_json(f))
    obj["feature_names"] = names
    return json.dumps(obj)


@pytest.mark.parametrize("names", [
    ["__import__('os').system('rm -rf /')", "b"],
    ["a\\b", "b"], ['a"', "b"], ["a{b}", "b"], ["$x$", "b"], ["a\nb", "b"], ["a\x00", "b"],
    ["", "b"], ["a", "a"], [1, "b"], ["x" * 201, "b"],
])
def test_formula_json_with_unsafe_names_is_refused(names: list) -> None:
    with pytest.raises(GepwbError, match="formula JSON"):
        formula_from_json(_json_with_names(names))


def test_names_that_are_not_identifiers_get_code_names_and_keep_their_latex() -> None:
    names = ("Speed (rpm)", "load %", "T_oil [°C]")
    f = Formula((F_("add", F_("mul", X_(0), X_(1)), X_(2)),), "add", names, 1.0, 2.0)
    codes = code_names(list(names))
    assert codes == ["Speed_rpm", "load", "T_oil_C"]
    assert "def model(*, Speed_rpm, load, T_oil_C):" in to_python(f)
    assert "double model(double Speed_rpm, double load, double T_oil_C)" in to_c(f)
    text = to_sympy_string(f)
    assert "Speed_rpm" in text and "(rpm)" not in text
    expr = parse_sympy_string(text, names)
    assert {s.name for s in expr.free_symbols} == set(names)
    line = latex_expression_line(to_latex(f, target="fuel #2 & more"))
    assert r"\mathrm{Speed\ (rpm)}" in line and r"\mathrm{load\ \%}" in line
    assert "%" not in line.replace(r"\%", "") and r"\#" in line and r"\&" in line
    from matplotlib.mathtext import MathTextParser  # it knows no \&, which LaTeX needs

    MathTextParser("agg").parse(f"${line.replace(chr(92) + '&', '')}$", dpi=72)


def test_code_names_are_unique_and_never_reserved() -> None:
    names = ["a b", "a_b", "a-b", "lambda", "np", "2x", "_t1", "int", "model"]
    codes = code_names(names)
    assert len(set(codes)) == len(codes)
    assert codes[1] == "a_b"  # a usable name keeps itself
    assert all(c.isidentifier() for c in codes)
    assert not {"lambda", "np", "int", "model", "_t1"} & set(codes)


@pytest.mark.parametrize("text", [
    "__import__('os').system('echo pwned')", "a.__class__", "(lambda: 1)()", "a[0]",
    "exec('1')", "getattr(a, 'b')", "'text'",
])
def test_sympy_text_parser_refuses_what_is_not_a_formula(text: str) -> None:
    with pytest.raises(GepwbError, match="not part of a formula|does not parse"):
        parse_sympy_string(text, ["a", "b"])


def test_latex_name_escapes_every_special_character() -> None:
    assert latex_name("speed_rpm") == r"\mathrm{speed\_rpm}"
    assert latex_name("a%b#c&d_e^f~g") == \
        r"\mathrm{a\%b}\#\mathrm{c}\&\mathrm{d\_e\hat{}f\sim{}g}"
    with pytest.raises(GepwbError):
        latex_name("a}b")


@pytest.mark.parametrize(("name", "tex"), [
    ("spark_advance_deg", r"\mathrm{spark\_advance\_deg}"),  # whole, never nested subscripts
    ("torque", r"\mathrm{torque}"), ("y_lag1", r"\mathrm{y\_lag1}"),
    ("x", "x"), ("x1", "x_{1}"), ("x_2", "x_{2}"), ("T_in", r"T_{\mathrm{in}}"),
    ("alpha", r"\alpha"), ("Omega3", r"\Omega_{3}"), ("lambda_", r"\mathrm{lambda\_}"),
])
def test_latex_name_prints_names_whole_and_symbols_as_math(name: str, tex: str) -> None:
    assert latex_name(name) == tex
