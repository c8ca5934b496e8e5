"""Floor 1: scikit-learn style parameter handling for every estimator in gepwb.

``__init__`` only stores its keyword arguments under the same names; :class:`ParamsMixin`
then gives ``get_params`` / ``set_params`` / ``clone`` and a readable ``repr``, as in
scikit-learn's estimator conventions (learned attributes end in ``_``).
"""

from __future__ import annotations

import inspect
from typing import Any, TypeVar

T = TypeVar("T", bound="ParamsMixin")


class ParamsMixin:
    """get_params/set_params from the signature of ``__init__``."""

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [
            p.name
            for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        ]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self: T, **params: Any) -> T:
        valid = set(self._param_names())
        for key, value in params.items():
            if key not in valid:
                raise ValueError(f"invalid parameter {key!r} for {type(self).__name__}")
            setattr(self, key, value)
        return self

    def clone(self: T) -> T:
        """A new, unfitted estimator with the same parameters."""
        return type(self)(**self.get_params())

    def __repr__(self) -> str:
        defaults = {
            p.name: p.default for p in inspect.signature(type(self).__init__).parameters.values()
        }
        shown = [
            f"{k}={v!r}" for k, v in self.get_params().items() if defaults.get(k, object()) != v
        ]
        return f"{type(self).__name__}({', '.join(shown)})"
