"""The 500 Hz loop's two computing hops composed: kinematics, then the controller, on one plant
sample (the graph's order without DDS; the dm_control ``Environment.step`` shape).

:class:`ControlLoop` is what tests, benchmarks and studies call when they want the workcell's
control on a plant without the replay node or the safety supervisor in between (those, with
the messages between every hop, are the in-process runner's: ``pam_pogo_control.inprocess``).
The plant is duck-typed: anything whose output has the CylinderStates fields (``step``,
``length_m``, ``pressure_a_pa``, ``pressure_b_pa``, ``supply_pressure_pa``, ``vented``), as
``pam_pogo_sim.physics.Plant.out`` has.
"""
from __future__ import annotations

from typing import Any

from pam_pogo_core.control import ControlOutput, Controller, Reference
from pam_pogo_core.kinematics import KinematicEstimate, KinematicsEstimator


class ControlLoop:
    """Kinematics then controller; ``step`` answers one plant sample."""

    def __init__(self, kinematics: KinematicsEstimator, controller: Controller) -> None:
        self.kinematics = kinematics
        self.controller = controller

    def step(self, sample: Any, *, armed: bool, reference: Reference | None = None
             ) -> tuple[KinematicEstimate, ControlOutput]:
        """The kinematic state of ``sample`` and the controller's answer to it (both reused
        by the next call)."""
        est = self.kinematics.update(sample.step, sample.length_m, sample.pressure_a_pa,
                                     sample.pressure_b_pa, sample.supply_pressure_pa,
                                     sample.vented)
        return est, self.controller.step_state(est, armed=armed, reference=reference)
