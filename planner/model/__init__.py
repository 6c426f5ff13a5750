"""The physics of any arm: Pinocchio models and Coal geometry.

* :mod:`~planner.model.robot`: URDF -> Pinocchio model, the frame convention;
* :mod:`~planner.model.kinematics`: forward kinematics, goal and start inverse kinematics;
* :mod:`~planner.model.dynamics`: batched RNEA (``pinocchio.rneaInParallel``);
* :mod:`~planner.model.collision`: link and obstacle geometry in Coal, batched checks;
* :mod:`~planner.model.certification`: the continuous-time collision certificate.
"""
