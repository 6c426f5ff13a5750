"""The compiled specialization for planar arms among circles (numba).

A fast path, never a second engine: every function here computes what the
general Pinocchio + Coal path of :mod:`planner.model` computes, and the tests
hold them equal on the same inputs (tests/test_kernels.py,
tests/test_backends.py); ``PLANNER_BACKEND=general`` turns it off.

* :mod:`~planner.planar.kernels`: the compiled loops (trajectory sampling,
  planar kinematics, clearances, closed-form dynamics, the search's passes);
* :mod:`~planner.planar.clearance`: analytic capsule-cylinder clearances;
* :mod:`~planner.planar.dynamics`: closed-form planar inverse dynamics.
"""
