"""A GEP formula as a differentiable PyTorch module, in float64.

:func:`to_torch` turns a decoded :class:`gepwb.engine.karva.Formula` into a
``torch.nn.Module`` whose ``forward(X)`` maps rows ``(n, features)`` to ``(n,)``. Each node
runs its primitive record's torch form (``Primitive.torch``; the built-ins' are in
:mod:`gepwb.engine.torch_forms`, with the protected semantics written with ``torch.where`` and
NaN-free gradients). A registered primitive without ``torch=`` gets one derived from its SymPy
builder by ``sympy.lambdify(..., modules="torch")`` (:func:`derive_torch`); where SymPy cannot
print it, ``GepwbError`` names the primitive and says to pass ``torch=``.
Operations follow the order of :meth:`Formula.evaluate` (genes linked left to right, then
``intercept + slope * linked``), so the module reproduces the numpy evaluator to rounding.

The formula's numerical constants, intercept and slope are ``nn.Parameter``\\ s (float64):
gradients reach them as well as the inputs, so the module can be fine-tuned or embedded in a
larger model. A function that is not a registered primitive raises ``GepwbError``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from gepwb.engine.karva import Formula, Tree
from gepwb.engine.primitives import PRIMITIVES, Primitive
from gepwb.errors import GepwbError


def _torch():
    import torch

    return torch


def derive_torch(prim: Primitive) -> Callable[..., Any]:
    """A torch form of a record without one: its exact SymPy builder on symbols, printed by
    ``sympy.lambdify(..., modules="torch")`` (protection ``Piecewise`` becomes ``torch.where``).

    Raises ``GepwbError`` naming the primitive (and saying to pass ``torch=`` to
    ``gepwb.register_primitive``) when SymPy cannot print the builder for torch.
    """
    import sympy as sp

    torch = _torch()
    syms = [sp.Symbol(f"_gepwb_arg{k}", real=True) for k in range(prim.arity)]
    hint = (f"primitive {prim.name!r} has no PyTorch form and SymPy cannot derive one; "
            "pass torch= to gepwb.register_primitive")
    try:
        fn = sp.lambdify(syms, prim.sympy(*syms), modules="torch")
    except Exception as exc:  # noqa: BLE001 - SymPy raises several kinds for "not printable"
        raise GepwbError(f"{hint} ({exc})") from None

    def form(*args):
        try:
            out = fn(*args)
        except Exception as exc:  # noqa: BLE001 - an unprintable function fails on call
            raise GepwbError(f"{hint} ({exc})") from None
        if not torch.is_tensor(out):  # a constant builder
            out = torch.full_like(args[0], float(out))
        return out

    return form


def _torch_forms(names: Sequence[str] | None = None) -> dict[str, Callable[..., Any]]:
    """Torch forms of the registered primitives (or of ``names``), from their records:
    ``Primitive.torch``, else :func:`derive_torch`."""
    chosen = PRIMITIVES.values() if names is None else (
        PRIMITIVES[n] for n in names if n in PRIMITIVES)
    return {p.name: p.torch if p.torch is not None else derive_torch(p) for p in chosen}


def _used(tree: Tree, out: set[str]) -> set[str]:
    if tree[0] == "f":
        out.add(tree[1])
        for child in tree[2]:
            _used(child, out)
    return out


def _collect_constants(tree: Tree, out: list[float]) -> None:
    if tree[0] == "c":
        out.append(float(tree[1]))
    elif tree[0] == "f":
        for child in tree[2]:
            _collect_constants(child, out)


def _check_supported(tree: Tree, forms: dict[str, Callable]) -> None:
    if tree[0] == "f":
        if tree[1] not in forms:
            raise GepwbError(f"unknown function {tree[1]!r}: no primitive of that name is "
                             f"registered (the torch export knows {', '.join(forms)})")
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
    used: set[str] = set()
    for gene in formula.genes:
        _used(gene, used)
    forms = _torch_forms(sorted(used))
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
