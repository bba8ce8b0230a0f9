"""Offline dynamic motion planner of Wang, Bobrow & Reinkensmeyer (2005).

Pelvic (stance-hip) motions that swing a paralyzed leg: the 10-DOF human model
(:mod:`.model`), the passive joint torques (:mod:`.passive`), quintic B-spline trajectories
(:mod:`.bspline`), the normative data (:mod:`.normative`), the cost of eq. (18) with its exact
gradient (:mod:`.problem`), the optimiser (:mod:`.solve`), the export to a replay reference
(:mod:`.export`) and the ``pam-pogo plan`` command (:mod:`.cli`). See docs/PLANNER.md.
"""
