"""Modules imported on first use: the compiled kernels and numba behind them.

``import planner`` does not import numba (about a second): the modules that
call the compiled kernels (:mod:`planner.planar.kernels`,
:mod:`planner.model.distance`) hold them through :func:`lazy_import`, which
imports them when one of their attributes is first read, that is, when a
command first runs a kernel.
"""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

__all__ = ["lazy_import"]


def lazy_import(name: str) -> ModuleType:
    """Module ``name``, executed when one of its attributes is first read.

    Args:
        name: Absolute module name.

    Returns:
        The module (the imported one, if it already is).
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ModuleNotFoundError(f"no module named {name!r}", name=name)
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
