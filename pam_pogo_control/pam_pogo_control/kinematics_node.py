"""Kinematics node (``ros2 run pam_pogo_control kinematics``).

Subscribes ``/pam/cylinder_states`` and publishes, for every sample, one ``/pam/kinematic_state``
with the same ``step`` and ``header.stamp`` as its input: the pelvis pose solved from the six PAM
cylinder lengths, the POGO hip angles and knee cylinder lengths, filtered velocities, the 10 x 9
cylinder-to-task Jacobian, net cylinder forces from the chamber pressures, task forces ``J^T f``
and the redundancy residual with its pass/fail (paper section II.A); the chamber pressures,
supply pressure and vent flag of the sample are forwarded so that the controller needs this one
message per step. The node is event-driven
(no timer in the loop): it computes when a sample arrives, so it works in lockstep and realtime
alike. The algorithms are in :mod:`pam_pogo_core.kinematics`; this is the message adapter.

Bad input (non-finite or beyond-stroke readings, no convergence) is published with
``valid=false`` and the last good values (never a NaN); the reason is counted and logged
throttled.

A managed node (:mod:`pam_pogo_common.lifecycle`): ``configure`` validates the parameters and
builds the solver; ``activate`` waits for ``/pam/cylinder_states``; inactive, it publishes
nothing.

Parameters: values in ``config/kinematics.yaml``, what each means in its ``declare`` below
(``ros2 param describe``); validated at start-up and on set, rejected with a reason.
"""
from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

from pam_pogo_common import qos
from pam_pogo_common.lifecycle import ManagedNode
from pam_pogo_common.losses import GapCounter, report_losses
from pam_pogo_common.node_main import run_node
from pam_pogo_common.params import (Validator, declare, in_range, integer, make_validator,
                                    non_negative, one_of, positive, sample_period,
                                    validate_startup)
from pam_pogo_core import topics
from pam_pogo_core.geometry import load_geometry
from pam_pogo_core.kinematics import estimator_from_params
from pam_pogo_core.timing import SAMPLE_PERIOD_S
from pam_pogo_msgs.msg import CylinderStates, KinematicState

_WARN_PERIOD_S = 2.0


# The validated parameters and their rules (the node's, and the in-process runner's).
PARAMETER_RULES: dict[str, Validator] = {
    'sample_period_s': sample_period,
    'velocity_cutoff_hz': in_range(0.0, 0.5 / SAMPLE_PERIOD_S, open_lo=True,
                                   open_hi=True, note='Hz (Nyquist)'),
    'velocity_filter_order': one_of(1, 2, note='(Butterworth order)'),
    'redundancy_bound_m': positive,
    'length_margin_m': non_negative,
    'max_gap_steps': integer(1),
    'max_iterations': integer(1),
    'tolerance': in_range(1e-12, 1e-3),
}


def fill_kinematic_state(est, stamp, out: KinematicState) -> KinematicState:
    """A :class:`~pam_pogo_core.kinematics.KinematicEstimate` into its message (also used by
    the in-process runner)."""
    out.header.stamp = stamp
    out.step = est.step
    out.position = est.position
    out.velocity = est.velocity
    out.task_force = est.task_force
    out.cylinder_length_m = est.cylinder_length_m
    out.cylinder_velocity_mps = est.cylinder_velocity_mps
    out.cylinder_force_n = est.cylinder_force_n
    out.length_jacobian = est.length_jacobian.reshape(-1)
    out.pressure_a_pa = est.pressure_a_pa
    out.pressure_b_pa = est.pressure_b_pa
    out.supply_pressure_pa = est.supply_pressure_pa
    out.vented = est.vented
    out.redundancy_residual_m = float(est.redundancy_residual_m)
    out.redundancy_ok = bool(est.redundancy_ok)
    out.valid = bool(est.valid)
    return out


class KinematicsNode(ManagedNode):
    """Thin adapter around :class:`pam_pogo_core.kinematics.KinematicsEstimator`."""

    def __init__(self) -> None:
        super().__init__('kinematics')
        declare(self, 'geometry_file', 'geometry.yaml', 'device geometry (the one the plant '
                'uses), a path or a name under the config directory', read_only=True)
        declare(self, 'sample_period_s', SAMPLE_PERIOD_S, 'plant sample period [s]', read_only=True)
        declare(self, 'velocity_cutoff_hz', 20.0,
                'cutoff of the Butterworth low-pass after the numerical derivative [Hz]')
        declare(self, 'velocity_filter_order', 2, 'Butterworth order of the velocity filter (1, 2)')
        declare(self, 'redundancy_bound_m', 1.0e-3,
                'largest RMS misfit of the six PAM lengths to the best 5-DOF pose [m]')
        declare(self, 'length_margin_m', 5.0e-3,
                'a reading beyond a cylinder stroke by more than this is invalid [m]')
        declare(self, 'max_gap_steps', 10,
                'more missed/invalid samples than this restart the velocity filters')
        declare(self, 'max_iterations', 10, 'Gauss-Newton iteration cap', read_only=True)
        declare(self, 'tolerance', 1.0e-6,
                'Gauss-Newton stops when the pose step is below this [m or rad]', read_only=True)

    def configure_node(self) -> None:
        self._rules = PARAMETER_RULES
        validate_startup(self, self._rules)
        self.geometry_file = self.get_parameter('geometry_file').value
        geom = load_geometry(self.geometry_file)
        p = {name: self.get_parameter(name).value for name in self._rules}
        self.estimator = estimator_from_params(geom, p)
        self.on_set_parameters(make_validator(self._rules, self._apply))
        self._msg = KinematicState()
        self._msg.header.frame_id = 'pam_base'
        self._was_valid = True
        # No QoS event handlers on the 500 Hz streams: each would be one more waitable the
        # single-threaded executor polls on every sample.
        self._pub = self.create_publisher(
            KinematicState, topics.KINEMATIC_STATE, qos.LOOP_WRITER,
            event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        # The newest sample (LOOP_LATEST): behind in realtime, answer the newest, not a
        # backlog; what it skips is counted from the steps and reported on /diagnostics.
        self.add_input(
            CylinderStates, topics.CYLINDER_STATES, self._on_cylinder_states, qos.LOOP_LATEST,
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self._gaps = GapCounter()
        report_losses(self, 'kinematics: loop input', {topics.CYLINDER_STATES: self._gaps},
                      'cylinder samples skipped (superseded or lost)')
        self.get_logger().info(
            f'kinematics configured: geometry {self.geometry_file}, velocity cutoff '
            f'{p["velocity_cutoff_hz"]} Hz (order {int(p["velocity_filter_order"])}), '
            f'redundancy bound {p["redundancy_bound_m"] * 1e3:.2f} mm')

    def deactivate_node(self) -> None:
        self.get_logger().info(f'{topics.CYLINDER_STATES}: {self._gaps.summary()}')

    def cleanup_node(self) -> None:
        self.estimator = None

    def _apply(self, params: list) -> None:
        est = self.estimator
        changed_filter = False
        cutoff = est.filter.cutoff_hz
        order = est.filter.order
        for prm in params:
            if prm.name == 'redundancy_bound_m':
                est.redundancy_bound_m = float(prm.value)
            elif prm.name == 'length_margin_m':
                est.set_length_margin(float(prm.value))
            elif prm.name == 'max_gap_steps':
                est.max_gap_steps = int(prm.value)
            elif prm.name == 'velocity_cutoff_hz':
                cutoff = float(prm.value)
                changed_filter = True
            elif prm.name == 'velocity_filter_order':
                order = int(prm.value)
                changed_filter = True
        if changed_filter:
            # A new filter starts from zero velocity; the next samples re-fill it.
            est.set_velocity_filter(cutoff, order)

    def _on_cylinder_states(self, msg: CylinderStates) -> None:
        self._gaps.add(msg.step)
        est = self.estimator.update(int(msg.step), msg.length_m, msg.pressure_a_pa,
                                    msg.pressure_b_pa, msg.supply_pressure_pa, msg.vented)
        out = fill_kinematic_state(est, msg.header.stamp, self._msg)
        self._pub.publish(out)
        if not est.valid:
            self.get_logger().warn(
                f'step {msg.step}: invalid cylinder sample ({est.reason}); holding the last good '
                f'pose; rejected so far: {self.estimator.reason_counts}',
                throttle_duration_sec=_WARN_PERIOD_S)
        elif not self._was_valid:
            self.get_logger().info(f'step {msg.step}: cylinder samples valid again',
                                   throttle_duration_sec=_WARN_PERIOD_S)
        self._was_valid = est.valid


def main() -> int:
    return run_node(KinematicsNode)


if __name__ == '__main__':
    raise SystemExit(main())
