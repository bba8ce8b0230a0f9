"""Force/PD controller node (``ros2 run pam_pogo_control controller``).

For every ``/pam/kinematic_state`` it publishes one ``/pam/valve_commands`` with the same
``step`` (the plant's lockstep waits for it) and one ``/pam/controller_status``, also when the
solution is invalid or the graph is vented: then mode ``safe`` with every valve closed (0.0).
The algorithms (eq. (1) PD with Table I gains, force distribution, nonlinear force tracking with
pressure-sum regulation) are in :mod:`pam_pogo_core.control`; this node converts messages.

Modes, and who decides them:

* The mode manager is the replay node (``/replay/set_mode``): it refuses unknown or unsafe
  switches and publishes ``/pam/reference`` with ``pam_active`` / ``pogo_active``. This node
  follows the references: position control on the PAM axes only where the current reference
  has ``pam_active``, on the POGO axes only where it has ``pogo_active``, backdrive (zero net
  force plus the weight compensation on z) elsewhere. It never does position control without a
  reference: with no reference stream (none received within ``reference_timeout_s`` of wall
  time) everything is backdrive.
* ``safe`` (valves closed) while ``/safety/status`` is VENTED or was never received (the graph
  starts vented), while the plant reports its relief valves open (``KinematicState.vented``),
  and while the kinematic state is invalid.
* ``/pam/mode`` (latched) is informational only (logged on change).

Lockstep determinism (ARCHITECTURE.md "Time"): for kinematic state k the reference with
``step == k`` is used if it has arrived; if a reference stream is active and it has not, the
answer waits (wall clock, at most ``reference_wait_s``) for it, then takes the newest. In
realtime (``use_sim_time`` false) the wait is capped at half a sample period: the plant does
not wait there, and a late answer is worse than one with the previous reference. The
chamber pressures come with the kinematic state (forwarded from the same CylinderStates sample),
so one message carries everything a step needs. A repeated kinematic state of the same step is
answered with the same command again.

Parameters: values in ``config/controller.yaml``, what each means in its ``declare`` below
(``ros2 param describe``); validated at start-up and on set, rejected with a reason.
"""
from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

from pam_pogo_common import qos
from pam_pogo_common.executor import taker
from pam_pogo_common.lifecycle import ManagedNode
from pam_pogo_common.losses import GapCounter, report_losses
from pam_pogo_common.node_main import run_node
from pam_pogo_common.params import (Validator, declare, floats, in_range, make_validator,
                                     sample_period, validate_startup)
from pam_pogo_core import topics
from pam_pogo_core.control import (TABLE_I_GAINS_D, TABLE_I_GAINS_P, Controller, Reference,
                                   ReferenceSelector, controller_from_params)
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import N_TASK, TASK_AXIS_NAMES, Geometry, load_geometry
from pam_pogo_core.modes import MODE_SAFE, REASON_REFERENCE_NOT_FINITE
from pam_pogo_core.timing import SAMPLE_PERIOD_S
from pam_pogo_msgs.msg import (ControllerStatus, KinematicState, ModeState,
                               ReferenceState, SafetyStatus, ValveCommands)

_LOG_PERIOD_S = 2.0


_FACTOR = in_range(0.0, 100.0, open_lo=True)     # a model-error factor


def parameter_rules(geom: Geometry) -> dict[str, Validator]:
    """The validated parameters and their rules (the node's, and the in-process runner's)."""
    supply = geom.supply_pressure_pa
    atm = geom.atmosphere_pa
    return {
        'sample_period_s': sample_period,
        'gains_p': floats(N_TASK, lo=0.0, names=TASK_AXIS_NAMES),
        'gains_d': floats(N_TASK, lo=0.0, names=TASK_AXIS_NAMES),
        'weight_compensation_n': in_range(0.0, 300.0),
        'friction_compensation': in_range(0.0, 1.0),
        'friction_smoothing_mps': in_range(0.0, 1.0, open_lo=True),
        'max_gain_scale': in_range(0.0, 10.0, open_lo=True),
        'engage_ramp_s': in_range(0.0, 10.0),
        'force_gain': in_range(0.0, 450.0, open_lo=True),
        'pressure_sum_gain': in_range(0.0, 450.0),
        'mean_pressure_pa': in_range(atm, supply, open_lo=True),
        'pressure_margin_pa': in_range(0.0, 0.25 * (supply - atm)),
        'force_rate_cutoff_hz': in_range(0.0, 200.0, open_lo=True),
        'force_limit_fraction': in_range(0.0, 1.0, open_lo=True),
        'valve_area_scale': _FACTOR,
        'piston_area_scale': _FACTOR,
        'dead_volume_scale': _FACTOR,
        'reference_wait_s': in_range(0.0, 10.0),
        'reference_timeout_s': in_range(0.0, 60.0, open_lo=True),
    }


def wait_bound(wait_s: float, realtime: bool) -> float:
    """How long an answer waits for a late reference: ``reference_wait_s``, in realtime at most
    half a sample period (the plant does not wait there)."""
    return min(wait_s, 0.5 * SAMPLE_PERIOD_S) if realtime else wait_s


def reference_rule_problem(wait_s: float, timeout_s: float, realtime: bool) -> str:
    """Why a wait/timeout pair cannot work, or '': a reference waited for as long as the
    stream's timeout would end the stream it belongs to (backdrive instead of the late
    reference)."""
    wait = wait_bound(wait_s, realtime)
    if timeout_s <= wait:
        return (f'reference_timeout_s = {timeout_s} s must be longer than the wait for a late '
                f'reference ({wait} s, reference_wait_s): a reference waited for that long '
                'would end the stream it belongs to')
    return ''


def fill_answer(out, stamp, step: int, v: ValveCommands, s: ControllerStatus) -> None:
    """A :class:`~pam_pogo_core.control.ControlOutput` into the valve command and the
    controller status of ``step`` (also used by the in-process runner)."""
    v.header.stamp = stamp
    v.step = step
    v.valve_a = out.valve_a
    v.valve_b = out.valve_b
    s.header.stamp = stamp
    s.step = step
    s.mode = out.mode
    s.reason = out.reason
    s.task_force_desired = out.task_force_desired
    s.force_desired_n = out.force_desired_n
    s.force_measured_n = out.force_measured_n
    s.force_error_n = out.force_error_n
    s.force_saturated = out.force_saturated.tolist()
    s.reference_used = out.reference_used
    s.reference_step = out.reference_step


class ControllerNode(ManagedNode):
    """Thin adapter around :class:`pam_pogo_core.control.Controller`."""

    def __init__(self) -> None:
        super().__init__('controller')
        declare(self, 'geometry_file', 'geometry.yaml',
                'device geometry and pneumatics (the plant\'s file)', read_only=True)
        declare(self, 'sample_period_s', SAMPLE_PERIOD_S, 'plant sample period [s]', read_only=True)
        declare(self, 'gains_p', list(TABLE_I_GAINS_P),
                'G_P of eq. (1) per task axis (Table I) [N/m or N m/rad]')
        declare(self, 'gains_d', list(TABLE_I_GAINS_D),
                'G_D of eq. (1) per task axis (Table I) [N s/m or N m s/rad]')
        declare(self, 'max_gain_scale', 3.0,
                'ceiling of the reference\'s gain multipliers (gain schedule x assistance level, '
                'pam_pogo_core.assist): the gains never exceed gains_p/gains_d times this')
        declare(self, 'engage_ramp_s', 0.5,
                'fade-in time of a joint group\'s PD force when it comes under position control '
                '(bumpless transfer from backdrive; 0: none) [s]')
        declare(self, 'weight_compensation_n', 60.0,
                'constant upward force on z that partially carries the device (paper: 40-80 N)')
        declare(self, 'friction_compensation', 0.8,
                'fraction of the modelled seal friction (geometry.yaml) added to the desired '
                'forces; 0 = the paper\'s zero-force backdrive, < 1 keeps the device dissipative')
        declare(self, 'friction_smoothing_mps', 0.01,
                'velocity scale of the smoothed Coulomb term tanh(v / v0) [m/s]')
        declare(self, 'force_gain', 150.0,
                'k_f of the force tracking error dynamics dF/dt = Fdot_d + k_f (F_d - F) [1/s]')
        declare(self, 'pressure_sum_gain', 20.0,
                'k_s of the pressure-sum regulation (second valve) [1/s]')
        declare(self, 'mean_pressure_pa', 1.6e5,
                'regulated mean chamber pressure, absolute; keeps pressure from building up [Pa]')
        declare(self, 'pressure_margin_pa', 1.0e4,
                'distance the pressure-sum target keeps each chamber from atmosphere/supply [Pa]')
        declare(self, 'force_rate_feedforward', True,
                'feed the derivative of the desired forces to the force tracker')
        declare(self, 'force_rate_cutoff_hz', 20.0,
                'low-pass cutoff of that derivative [Hz]', read_only=True)
        declare(self, 'valve_lag_compensation', True,
                'invert the servovalve spool lag of the valve model', read_only=True)
        declare(self, 'force_limit_fraction', 0.9,
                'fraction of the supply-pressure force range that is commanded', read_only=True)
        declare(self, 'valve_area_scale', 1.0,
                'model error: controller valve orifice = plant value times this', read_only=True)
        declare(self, 'piston_area_scale', 1.0,
                'model error: controller piston areas = plant value times this', read_only=True)
        declare(self, 'dead_volume_scale', 1.0,
                'model error: controller dead volumes = plant value times this', read_only=True)
        declare(self, 'reference_wait_s', 2.0,
                'longest wall-clock wait for the reference of the current step (lockstep; keep '
                'it below the plant\'s lockstep_timeout_s) [s]')
        declare(self, 'reference_timeout_s', 10.0,
                'no reference within this wall time: no reference stream, backdrive (longer '
                'than reference_wait_s) [s]')
        self.controller: Controller | None = None

    def configure_node(self) -> None:
        self.geometry_file = self.get_parameter('geometry_file').value
        geom = load_geometry(self.geometry_file)
        self._rules = parameter_rules(geom)
        validate_startup(self, self._rules)
        p = {name: self.get_parameter(name).value
             for name in (*self._rules, 'force_rate_feedforward', 'valve_lag_compensation')}
        self.controller = controller_from_params(geom, p)
        self._realtime = not bool(self.get_parameter('use_sim_time').value)
        why = self._reference_rule_broken(p['reference_wait_s'], p['reference_timeout_s'])
        if why:
            raise ConfigError(f'controller: {why}')
        self.selector = ReferenceSelector(wait_s=self._wait_bound(p['reference_wait_s']),
                                          active_window_s=p['reference_timeout_s'])
        self._validator = make_validator(self._rules)
        self.on_set_parameters(self._on_set_parameters)

        # State from the latched and side streams.
        self._armed = False
        self._safety_seen = False
        self._mode_state = ''
        self._pending: KinematicState | None = None
        self._last_step: int | None = None

        self._valves = ValveCommands()
        self._status = ControllerStatus()
        # No QoS event handlers on the 500 Hz streams: each would be one more waitable the
        # single-threaded executor polls on every sample (the latched ones keep the defaults).
        quiet_pub = PublisherEventCallbacks(use_default_callbacks=False)
        quiet_sub = SubscriptionEventCallbacks(use_default_callbacks=False)
        self._valves_pub = self.create_publisher(ValveCommands, topics.VALVE_COMMANDS,
                                                 qos.LOOP_WRITER, event_callbacks=quiet_pub)
        self._status_pub = self.create_publisher(ControllerStatus, topics.CONTROLLER_STATUS,
                                                 qos.LOOP_WRITER, event_callbacks=quiet_pub)
        # The plant must hear the commands before this node may close the loop.
        self.require_output(self._valves_pub, 'the plant')
        # The wait for a late reference is wall time: in lockstep sim time stands still
        # while the plant waits for this very answer.
        self._wait_timer = self.create_timer(max(self.selector.wait_s, 1e-4),
                                             self._on_wait_timeout,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._wait_timer.cancel()
        # Inputs: the safety status (latched; safety comes up before the controller, which
        # closes the loop) and the reference are needed to activate; the mode is informational.
        safety_sub = self.add_input(SafetyStatus, topics.SAFETY_STATUS, self._on_safety,
                                    qos.LATCHED)
        self._take_safety = taker(safety_sub)
        self.add_input(ModeState, topics.MODE, self._on_mode, qos.LATCHED, required=False)
        self.add_input(ReferenceState, topics.REFERENCE, self._on_reference, qos.LOOP,
                       event_callbacks=quiet_sub)
        # The newest state (LOOP_LATEST): behind in realtime, answer the newest, not a
        # backlog; what it skips is counted from the steps and reported on /diagnostics.
        self.add_input(KinematicState, topics.KINEMATIC_STATE, self._on_kinematic_state,
                       qos.LOOP_LATEST, event_callbacks=quiet_sub)
        self._gaps = GapCounter()
        report_losses(self, 'controller: loop input', {topics.KINEMATIC_STATE: self._gaps},
                      'kinematic states skipped (superseded or lost)')
        self.get_logger().info(
            f'controller configured: geometry {self.geometry_file}, weight compensation '
            f'{p["weight_compensation_n"]} N, k_f {p["force_gain"]} 1/s, mean pressure '
            f'{p["mean_pressure_pa"] / 1e3:.0f} kPa; safe until /safety/status is ARMED')

    # -- parameters --------------------------------------------------------------------------
    def _on_set_parameters(self, params: list):
        result = self._validator(params)
        if not result.successful:
            return result
        ctl = self.controller
        values = {prm.name: prm.value for prm in params}
        why = self._reference_rule_broken(
            float(values.get('reference_wait_s', self.get_parameter('reference_wait_s').value)),
            float(values.get('reference_timeout_s',
                             self.get_parameter('reference_timeout_s').value)))
        if why:
            result.successful = False
            result.reason = why
            return result
        # Apply all-or-nothing: build the new settings first, then commit.
        try:
            gains_p = values.get('gains_p', ctl.gains_p)
            gains_d = values.get('gains_d', ctl.gains_d)
            ctl.set_gains(gains_p, gains_d)
            if 'weight_compensation_n' in values:
                ctl.set_weight_compensation(values['weight_compensation_n'])
            if 'max_gain_scale' in values:
                ctl.set_max_gain_scale(values['max_gain_scale'])
            if 'engage_ramp_s' in values:
                ctl.set_engage_ramp(values['engage_ramp_s'])
            if 'friction_compensation' in values or 'friction_smoothing_mps' in values:
                ctl.set_friction_compensation(
                    values.get('friction_compensation', ctl.friction_compensation),
                    values.get('friction_smoothing_mps', ctl.friction_smoothing_mps))
        except ConfigError as exc:
            result.successful = False
            result.reason = str(exc)
            return result
        tr = ctl.tracker
        if 'force_gain' in values:
            tr.force_gain = float(values['force_gain'])
        if 'pressure_sum_gain' in values:
            tr.pressure_sum_gain = float(values['pressure_sum_gain'])
        if 'mean_pressure_pa' in values:
            tr.mean_pressure_pa = float(values['mean_pressure_pa'])
        if 'pressure_margin_pa' in values:
            tr.pressure_margin_pa = float(values['pressure_margin_pa'])
        if 'force_rate_feedforward' in values:
            ctl.force_rate_feedforward = bool(values['force_rate_feedforward'])
        if 'reference_wait_s' in values:
            self.selector.wait_s = self._wait_bound(float(values['reference_wait_s']))
            self._rebuild_wait_timer(self.selector.wait_s)
        if 'reference_timeout_s' in values:
            self.selector.active_window_s = float(values['reference_timeout_s'])
        return result

    def _reference_rule_broken(self, wait_s: float, timeout_s: float) -> str:
        return reference_rule_problem(wait_s, timeout_s, self._realtime)

    def _wait_bound(self, wait_s: float) -> float:
        return wait_bound(wait_s, self._realtime)

    def _rebuild_wait_timer(self, wait_s: float) -> None:
        self._wait_timer.timer_period_ns = int(max(wait_s, 1e-4) * 1e9)
        self._wait_timer.cancel()

    def deactivate_node(self) -> None:
        # Inactive, the controller commands nothing: the plant closes its valves (lockstep:
        # steps without a command after its timeout; realtime: a command gone stale).
        self._wait_timer.cancel()
        self._pending = None
        self._last_step = None
        self.get_logger().info(f'{topics.KINEMATIC_STATE}: {self._gaps.summary()}')

    def cleanup_node(self) -> None:
        self.controller = None

    # -- side streams ------------------------------------------------------------------------
    def _on_safety(self, msg: SafetyStatus) -> None:
        armed = msg.state == SafetyStatus.STATE_ARMED
        if armed != self._armed or not self._safety_seen:
            self.get_logger().info(f'safety status {"ARMED" if armed else "VENTED"}'
                                   f'{": " + msg.message if msg.message else ""}')
            if armed and not self._armed:
                self.controller.reset()        # fresh valve model and force-rate filter
        self._armed = armed
        self._safety_seen = True

    def _on_mode(self, msg: ModeState) -> None:
        if msg.mode != self._mode_state:
            self.get_logger().info(f'workcell mode {msg.mode!r} (informational; the references '
                                   'decide position or backdrive)')
        self._mode_state = msg.mode

    def _on_reference(self, msg: ReferenceState) -> None:
        step = int(msg.step)
        self.selector.add(step, msg, time.monotonic())
        pending = self._pending
        if pending is not None and int(pending.step) == step:
            self._try_answer(pending, waited=False)

    # -- the loop ----------------------------------------------------------------------------
    def _on_kinematic_state(self, msg: KinematicState) -> None:
        # A safety status delivered before this sample counts for it, whichever callback the
        # executor would have run first (lockstep: the step the workcell arms on is the same
        # in every run).
        take = self._take_safety
        if take is not None:
            while (status := take()) is not None:
                self._on_safety(status)
        if self._pending is not None:
            # A newer state while waiting (realtime): answer the old one now, with what is here.
            old = self._pending
            self._try_answer(old, waited=True)
        step = int(msg.step)
        self._gaps.add(step)
        if self._last_step is not None and step == self._last_step:
            # The plant re-published the sample (discovery): the same answer again.
            self._valves_pub.publish(self._valves)
            self._status_pub.publish(self._status)
            return
        self._try_answer(msg, waited=False)

    def _on_wait_timeout(self) -> None:
        self._wait_timer.cancel()
        if self._pending is not None:
            self._try_answer(self._pending, waited=True)

    def _try_answer(self, msg: KinematicState, waited: bool) -> None:
        step = int(msg.step)
        reference = None
        if msg.valid:
            # Waited for even while safe (ReferenceSelector.choose): in lockstep a replay node
            # ten samples behind would trip the gait_phase watchdog the moment the workcell arms.
            decision, reference = self.selector.choose(step, time.monotonic(), waited,
                                                       self._armed)
            if decision == ReferenceSelector.WAIT and not waited:
                if self._pending is not msg:
                    self._pending = msg
                    self._wait_timer.reset()
                return
        if self._pending is not None:
            self._pending = None
            self._wait_timer.cancel()
        self._answer(msg, reference)

    def _answer(self, msg: KinematicState, reference: Reference | None) -> None:
        step = int(msg.step)
        out = self.controller.step_state(msg, armed=self._armed, reference=reference)
        fill_answer(out, msg.header.stamp, msg.step, self._valves, self._status)
        self._valves_pub.publish(self._valves)
        self._status_pub.publish(self._status)
        self._last_step = step
        if out.mode == MODE_SAFE and self._armed:
            self.get_logger().warn(f'step {step}: safe mode ({out.reason}), valves closed',
                                   throttle_duration_sec=_LOG_PERIOD_S)
        elif out.reason == REASON_REFERENCE_NOT_FINITE:
            self.get_logger().warn(f'step {step}: reference {reference.step} has non-finite '
                                   'values; ignored (backdrive)',
                                   throttle_duration_sec=_LOG_PERIOD_S)


def main() -> int:
    return run_node(ControllerNode)


if __name__ == '__main__':
    raise SystemExit(main())
