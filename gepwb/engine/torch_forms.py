"""PyTorch forms of the built-in primitives, referenced by their records (``Primitive.torch``).

Each takes and returns float64 tensors with the protected semantics of
:mod:`gepwb.engine.primitives` written with ``torch.where`` (``a / b`` is 1 where
``|b| <= 1e-10``, ``ln|x|`` is 0 where ``|x| <= 1e-10``, ``sqrt`` and ``pow`` take ``|x|``).
The guarded operand is replaced before the operation as well as after it, so the branch that is
not taken never produces NaN gradients; ``sqrt|x|`` and ``|a|^b`` take gradient 0 with respect to
``x`` (or ``a``) where it is exactly 0, instead of an infinite one. ``torch`` is imported on first
call, so the engine loads without it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

EPS = 1e-10  # the value of gepwb.engine.primitives.EPS (that module imports this one)


def _t():
    import torch

    return torch


def _guarded(x: Any, fn: Callable, fallback: float, use_abs: bool = False) -> Any:
    torch = _t()
    ax = torch.abs(x)
    ok = ax > EPS
    arg = ax if use_abs else x
    return torch.where(ok, fn(torch.where(ok, arg, torch.ones_like(arg))),
                       torch.full_like(x, fallback))


def add(a: Any, b: Any) -> Any:
    return _t().add(a, b)


def sub(a: Any, b: Any) -> Any:
    return _t().sub(a, b)


def mul(a: Any, b: Any) -> Any:
    return _t().mul(a, b)


def div(a: Any, b: Any) -> Any:
    """a / b, and 1 where |b| <= EPS."""
    torch = _t()
    ok = torch.abs(b) > EPS
    return torch.where(ok, a / torch.where(ok, b, torch.ones_like(b)), torch.ones_like(a))


def pow_(a: Any, b: Any) -> Any:
    """|a|^b; where a = 0 the value is numpy's 0^b (0, 1 or inf), cut from the graph."""
    torch = _t()
    aa = torch.abs(a)
    pos = aa > 0
    base = torch.where(pos, aa, torch.ones_like(aa))
    at_zero = torch.pow(torch.zeros_like(aa), b.detach())
    return torch.where(pos, torch.pow(base, b), at_zero)


def exp(x: Any) -> Any:
    return _t().exp(x)


def ln(x: Any) -> Any:
    """ln|x|, and 0 where |x| <= EPS."""
    return _guarded(x, _t().log, 0.0, use_abs=True)


def log10(x: Any) -> Any:
    """log10|x|, and 0 where |x| <= EPS."""
    return _guarded(x, _t().log10, 0.0, use_abs=True)


def sqrt(x: Any) -> Any:
    """sqrt|x|, with gradient 0 (not inf) where x = 0, so 0 * inf never makes a NaN."""
    torch = _t()
    ax = torch.abs(x)
    pos = ax > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, ax, torch.ones_like(ax))), ax * 0)


def sq(x: Any) -> Any:
    return _t().square(x)


def cube(x: Any) -> Any:
    return x * x * x


def inv(x: Any) -> Any:
    """1 / x, and 1 where |x| <= EPS."""
    return _guarded(x, _t().reciprocal, 1.0)


def sin(x: Any) -> Any:
    return _t().sin(x)


def cos(x: Any) -> Any:
    return _t().cos(x)


def tanh(x: Any) -> Any:
    return _t().tanh(x)
