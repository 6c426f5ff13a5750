"""The planning task: scenario, chromosome, trajectory, objective and their checks.

* :mod:`~planner.task.scenario`: scenario files (TOML), validation, defaults;
* :mod:`~planner.task.problem`: scenario -> built problem (robot, geometry, start);
* :mod:`~planner.task.chromosome`: the gene layout, bounds and decoding;
* :mod:`~planner.task.trajectory`: quartic segments through via points, a quintic to the goal;
* :mod:`~planner.task.objective`: the paper's indices, penalty and fitness;
* :mod:`~planner.task.verification`: the dense, certified re-check of a plan.
"""
