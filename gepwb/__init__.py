"""gepwb: an evolutionary symbolic-regression workbench for engine modelling.

The public Python API is scikit-learn style::

    from gepwb import GEPRegressor
    model = GEPRegressor(generations=500, random_state=0).fit(X, y, feature_names=["a", "b"])
    print(model.sympy(), model.latex())
"""

from __future__ import annotations

from gepwb.version import __version__

__all__ = ["GEPRegressor", "__version__", "load_run", "register_fitness", "register_primitive",
           "unregister_fitness", "unregister_primitive"]

#: the extension points (gplearn's make_function / make_fitness), by module
_EXTENSIONS = {"register_primitive": "gepwb.engine.extend",
               "unregister_primitive": "gepwb.engine.extend",
               "register_fitness": "gepwb.engine.fitness",
               "unregister_fitness": "gepwb.engine.fitness"}


def __getattr__(name: str):  # lazy: keep ``import gepwb`` cheap for the CLI
    if name == "GEPRegressor":
        from gepwb.engine.regressor import GEPRegressor

        return GEPRegressor
    if name == "load_run":
        from gepwb.load import load_run

        return load_run
    if name in _EXTENSIONS:
        import importlib

        return getattr(importlib.import_module(_EXTENSIONS[name]), name)
    raise AttributeError(f"module 'gepwb' has no attribute {name!r}")
