"""A GEP formula as a differentiable PyTorch module, in float64.

:func:`to_torch` turns a decoded :class:`gepwb.engine.karva.Formula` into a
``torch.nn.Module`` whose ``forward(X)`` maps rows ``(n, features)`` to ``(n,)``, with the
protected semantics of :mod:`gepwb.engine.primitives` written with ``torch.where`` (``a / b`` is
1 where ``|b| <= 1e-10``, ``ln|x|`` is 0 where ``|x| <= 1e-10``, ``sqrt`` and ``pow`` take
``|x|``). The guarded operand is replaced before the operation as well as after it, so the
branch that is not taken never produces NaN gradients; likewise ``sqrt|x|`` and ``|a|^b`` take
gradient 0 with respect to ``x`` (or ``a``) where it is exactly 0, instead of an infinite one.
Operations follow the order of :meth:`Formula.evaluate` (genes linked left to right, then
``intercept + slope * linked``), so the module reproduces the numpy evaluator to rounding.

The formula's numerical constants, intercept and slope are ``nn.Parameter``\\ s (float64):
gradients reach them as well as the inputs, so the module can be fine-tuned or embedded in a
larger model. A primitive with no torch form here (a user's primitive) raises ``GepwbError``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from gepwb.engine.karva import Formula, Tree
from gepwb.engine.primitives import EPS
from gepwb.errors import GepwbError


def _torch():
    import torch

    return torch


def _guarded(x, fn: Callable, fallback: float, use_abs: bool = False):
    torch = _torch()
    ax = torch.abs(x)
    ok = ax > EPS
    arg = ax if use_abs else x
    return torch.where(ok, fn(torch.where(ok, arg, torch.ones_like(arg))),
                       torch.full_like(x, fallback))


def _sqrt_abs(x):
    """sqrt|x|, with gradient 0 (not inf) where x = 0, so 0 * inf never makes a NaN."""
    torch = _torch()
    ax = torch.abs(x)
    pos = ax > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, ax, torch.ones_like(ax))), ax * 0)


def _pow_abs(a, b):
    """|a|^b; where a = 0 the value is numpy's 0^b (0, 1 or inf), cut from the graph."""
    torch = _torch()
    aa = torch.abs(a)
    pos = aa > 0
    base = torch.where(pos, aa, torch.ones_like(aa))
    at_zero = torch.pow(torch.zeros_like(aa), b.detach())
    return torch.where(pos, torch.pow(base, b), at_zero)


def _torch_forms() -> dict[str, Callable[..., Any]]:
    torch = _torch()
    return {
        "add": torch.add,
        "sub": torch.sub,
        "mul": torch.mul,
        "div": lambda a, b: torch.where(
            torch.abs(b) > EPS, a / torch.where(torch.abs(b) > EPS, b, torch.ones_like(b)),
            torch.ones_like(a)),
        "pow": _pow_abs,
        "exp": torch.exp,
        "ln": lambda x: _guarded(x, torch.log, 0.0, use_abs=True),
        "log10": lambda x: _guarded(x, torch.log10, 0.0, use_abs=True),
        "sqrt": _sqrt_abs,
        "sq": torch.square,
        "cube": lambda x: x * x * x,
        "inv": lambda x: _guarded(x, torch.reciprocal, 1.0),
        "sin": torch.sin,
        "cos": torch.cos,
        "tanh": torch.tanh,
    }


def _collect_constants(tree: Tree, out: list[float]) -> None:
    if tree[0] == "c":
        out.append(float(tree[1]))
    elif tree[0] == "f":
        for child in tree[2]:
            _collect_constants(child, out)


def _check_supported(tree: Tree, forms: dict[str, Callable]) -> None:
    if tree[0] == "f":
        if tree[1] not in forms:
            raise GepwbError(f"primitive {tree[1]!r} has no PyTorch form; the torch export "
                             f"knows {', '.join(forms)}")
        for child in tree[2]:
            _check_supported(child, forms)


def to_torch(formula: Formula, feature_names: Sequence[str] | None = None):
    """The formula as a float64 ``torch.nn.Module``: ``module(X)`` with X of shape (n, d).

    ``feature_names`` (default: the formula's) only checks that the caller's column order is
    the formula's; ``module.feature_names`` records it.
    """
    torch = _torch()
    names = tuple(formula.feature_names)
    if feature_names is not None and tuple(feature_names) != names:
        raise GepwbError(f"feature names {list(feature_names)} differ from the formula's "
                         f"{list(names)}")
    forms = _torch_forms()
    for gene in formula.genes:
        _check_supported(gene, forms)
    consts: list[float] = []
    for gene in formula.genes:
        _collect_constants(gene, consts)

    class GEPModule(torch.nn.Module):
        """A GEP formula: ``intercept + slope * link(genes)`` (see gepwb.export.torch_export)."""

        def __init__(self) -> None:
            super().__init__()
            self.feature_names = names
            self.linker = formula.linker
            self.constants = torch.nn.Parameter(torch.tensor(consts, dtype=torch.float64))
            self.intercept = torch.nn.Parameter(
                torch.tensor(formula.intercept, dtype=torch.float64))
            self.slope = torch.nn.Parameter(torch.tensor(formula.slope, dtype=torch.float64))

        def _gene(self, tree: Tree, X, k: list[int]):
            if tree[0] == "x":
                return X[:, tree[1]]
            if tree[0] == "c":
                i = k[0]
                k[0] += 1
                return self.constants[i].expand(X.shape[0])
            return forms[tree[1]](*(self._gene(child, X, k) for child in tree[2]))

        def forward(self, X):
            X = torch.as_tensor(X, dtype=torch.float64)
            if X.ndim == 1:
                X = X[:, None]
            if X.ndim != 2 or X.shape[1] != len(names):
                raise GepwbError(f"X must have shape (n, {len(names)}), got {tuple(X.shape)}")
            k = [0]
            outs = [self._gene(gene, X, k) for gene in formula.genes]
            linked = outs[0]
            for out in outs[1:]:
                linked = linked + out if self.linker == "add" else linked * out
            return self.intercept + self.slope * linked

    return GEPModule()
