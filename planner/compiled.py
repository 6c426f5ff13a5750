"""The numba decorators of the package's compiled modules, defined once.

Every compiled kernel (:mod:`planner.planar.kernels`,
:mod:`planner.search.between`, :mod:`planner.model.spatial_ik_kernels`,
:mod:`planner.task.time_optimal`) is cached on disk, releases the GIL (the
callers split batches over threads: :mod:`planner.parallel`) and follows
numpy's floating-point error model (a division by zero gives inf, not an
exception).  Importing this module imports numba; ``import planner`` does not.
"""

from __future__ import annotations

from numba import njit

__all__ = ["inner", "jit"]

#: Kernels that Python calls.
jit = njit(cache=True, nogil=True, error_model="numpy")

#: Inner functions: compiled once for all their callers, called only from
#: compiled code, so without the wrappers that let Python call them (about a
#: third of the compile time when they had them).  numba's IR inlining
#: (``inline="always"``) was dropped: it made their callers' compile longer,
#: for no run time measurable here.
inner = njit(  # type: ignore[call-overload]  # options the stubs omit
    cache=True, nogil=True, error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True
)
