"""What a plan turns into: tables, result.json, figures and the meshcat replay.

* :mod:`~planner.output.report`: Tables 1-2 and result.json;
* :mod:`~planner.output.figures`: the paper's Figures 6-13 (matplotlib);
* :mod:`~planner.output.replay`, :mod:`~planner.output.viewer`: live and one-file HTML replay.
"""
