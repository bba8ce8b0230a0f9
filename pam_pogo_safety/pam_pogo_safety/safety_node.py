"""Safety node of the PAM/POGO workcell: watchdog, fault monitors and venting.

``ros2 run pam_pogo_safety safety``. A thin adapter around
:class:`pam_pogo_core.safety.SafetySupervisor` (Aoyagi et al. 2007, section II.A.1): it feeds
every watched stream's messages to the monitors and, in the very callback that trips one,
publishes the latched vent command straight to the plant (``/pam/vent``, never through the
controller), then the latched ``/safety/status``. It publishes a ``/safety/heartbeat`` for every
``CylinderStates`` it processes, after the vent decision for that sample, so a plant that waits
for it sees the vent no later than the heartbeat; the plant's dead-man vents when it stops.

Services (std_srvs/Trigger): ``/safety/reset`` arms (refused with the reasons while a fault
condition holds or a watched stream is unhealthy; on success publishes vent=false, asks
``/plant/reset_vent`` asynchronously and publishes ARMED), ``/safety/operator_vent`` and
``/safety/patient_vent`` (manual switches, vent at once, latched). The node starts VENTED.

Time: every monitor runs in the node's clock (sim time in lockstep, system time in realtime).
The in-loop monitors run per message; the age of every stream is also checked on every /clock
tick the node's time source applies (sim time) or by a wall-clock timer (realtime), so that a
stream that stops entirely (including the plant's) trips its watchdog.
"""
from __future__ import annotations

import math
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pam_pogo_msgs.msg import (ControllerStatus, CylinderStates, GaitPhase, Heartbeat,
                               KinematicState, SafetyStatus, VentCommand)
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException
from std_srvs.srv import Trigger

from pam_pogo_common import qos
from pam_pogo_common.executor import taker
from pam_pogo_common.lifecycle import ManagedNode
from pam_pogo_common.node_main import run_node
from pam_pogo_common.writers import SingleWriterWatch
from pam_pogo_core import topics
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import load_geometry
from pam_pogo_core.modes import MODE_SAFE
from pam_pogo_core.safety import (NODE_ONLY_PARAMETERS, STREAM_SOURCE, STREAMS, Fault,
                                  LimitMonitor, Monitor, SafetyConfig, SafetyState,
                                  SafetySupervisor, WatchdogMonitor, supervisor_config)
from pam_pogo_core.timing import seconds_to_ns, set_stamp_ns, stamp_s

_HARDWARE_ID = 'pam_pogo'
_WRITER_CHECK_PERIOD_S = 0.1
# Streams that must have exactly one writer (the plant watches its own inputs among them).
_SINGLE_WRITER_TOPICS = (topics.VALVE_COMMANDS, topics.VENT, topics.REFERENCE,
                         topics.SAFETY_HEARTBEAT)

# name -> (default, description, read_only). Defaults are SafetyConfig's; config/safety.yaml
# sets them explicitly. Units are in the names.
_DEFAULTS = SafetyConfig()
_PARAMETERS: dict[str, tuple[Any, str, bool]] = {
    'geometry_file': ('geometry.yaml', 'device geometry (hard stops, stroke, supply)', True),
    'watched_streams': (list(STREAMS), 'streams watched (each is its node\'s heartbeat); must '
                        'include cylinder_states', True),
    'watchdog_timeout_s': (list(_DEFAULTS.watchdog_timeout_s), 'watchdog timeout per watched '
                           'stream [s], in the node clock', False),
    'watchdog_check_period_s': (0.004, 'realtime only: period of the wall-clock timer that '
                                'checks stream ages [s] (sim time checks on every /clock tick)',
                                True),
    'arm_wall_timeout_s': (_DEFAULTS.arm_wall_timeout_s, 'arming needs every stream seen within '
                           'this wall time [s]', False),
    'redundancy_residual_max_m': (_DEFAULTS.redundancy_residual_max_m, 'inconsistent '
                                  'kinematics: RMS misfit bound of the six PAM lengths [m]', False),
    'redundancy_window_s': (_DEFAULTS.redundancy_window_s, 'debounce window [s]', False),
    'kinematics_invalid_window_s': (_DEFAULTS.kinematics_invalid_window_s, 'kinematics '
                                    'valid=false this long trips [s]', False),
    'pelvis_velocity_limit': (list(_DEFAULTS.pelvis_velocity_limit), 'over-speed limits x, y, '
                              'z [m/s], rotation, obliquity [rad/s]', False),
    'pogo_velocity_limit': (list(_DEFAULTS.pogo_velocity_limit), 'over-speed limits left hip '
                            '[rad/s], left knee cylinder [m/s], right hip, right knee', False),
    'overspeed_window_s': (_DEFAULTS.overspeed_window_s, 'debounce window [s]', False),
    'force_error_max_n': (list(_DEFAULTS.force_error_max_n), 'force-tracking error bound per '
                          'cylinder [N]', False),
    'force_error_window_s': (_DEFAULTS.force_error_window_s, 'debounce window [s]', False),
    'rotation_limit_rad': (_DEFAULTS.rotation_limit_rad, 'pelvic rotation hard-stop limit '
                           '[rad]', False),
    'obliquity_limit_rad': (_DEFAULTS.obliquity_limit_rad, 'pelvic obliquity hard-stop limit '
                            '[rad]', False),
    'hard_stop_window_s': (_DEFAULTS.hard_stop_window_s, 'debounce window [s]', False),
    'chamber_pressure_min_pa': (_DEFAULTS.chamber_pressure_min_pa, 'chamber pressure lower '
                                'bound, absolute [Pa]', False),
    'chamber_pressure_max_pa': (_DEFAULTS.chamber_pressure_max_pa, 'chamber pressure upper '
                                'bound, absolute [Pa]', False),
    'supply_pressure_min_pa': (_DEFAULTS.supply_pressure_min_pa, 'supply pressure lower bound, '
                               'absolute [Pa]', False),
    'supply_pressure_max_pa': (_DEFAULTS.supply_pressure_max_pa, 'supply pressure upper bound, '
                               'absolute [Pa]', False),
    'pressure_window_s': (_DEFAULTS.pressure_window_s, 'debounce window [s]', False),
    'cylinder_length_margin_m': (0.005, 'potentiometer range: stroke widened by this [m]', False),
    'cylinder_length_window_s': (_DEFAULTS.cylinder_length_window_s, 'debounce window [s]',
                                 False),
    'plant_vent_grace_s': (_DEFAULTS.plant_vent_grace_s, 'plant vent state may disagree with '
                           'the command this long [s]', False),
    'missed_cycles_max': (_DEFAULTS.missed_cycles_max, 'vent after this many plant cycles in a '
                          'row stepped without their valve command (realtime deadlines)', False),
    'reset_clear_s': (_DEFAULTS.reset_clear_s, 'a reset is refused until every fault condition '
                      'has been clear this long [s]', False),
    'diagnostics_period_s': (0.5, 'period of /diagnostics and of the fault_active refresh, wall '
                             'clock [s]', True),
    'diagnostics_warn_ratio': (0.8, 'a limit monitor (speeds, force error, stops, redundancy) '
                               'whose value reached this fraction of its limit since the last '
                               '/diagnostics is WARN there, with a log line: the operator\'s '
                               'warning before a vent, in (0, 1]', True),
}
# Parameters that are the node's, not the supervisor's.
_NODE_ONLY = NODE_ONLY_PARAMETERS


def fill_vent(msg: VentCommand, vent: bool, reason: str, t: float, last_ns: int,
              number: int) -> int:
    """A vent command (``number``: vents so far, the heartbeat's count) stamped at ``t`` [s], or
    1 ns after the previous command when sim time stands still: every command is distinct (a
    receiver that drops repeated commands must not drop a new switch press). Returns the stamp
    [ns]; also used by the in-process runner."""
    ns = max(seconds_to_ns(t), last_ns + 1)
    set_stamp_ns(msg.header.stamp, ns)
    msg.vent = vent
    msg.reason = reason
    msg.number = number
    return ns


def status_message(sup: SafetySupervisor) -> SafetyStatus:
    """The supervisor's state as the latched /safety/status message (stamped with the newest
    sample's time); also used by the in-process runner."""
    msg = SafetyStatus()
    set_stamp_ns(msg.header.stamp, seconds_to_ns(sup.now_s if math.isfinite(sup.now_s) else 0.0))
    msg.state = int(sup.state)
    msg.fault_active = bool(sup.blocking_reasons())
    fault: Fault | None = sup.latched
    if fault is not None:
        msg.fault_name = fault.name
        msg.fault_value = float(fault.value) if math.isfinite(fault.value) else float('nan')
        msg.fault_threshold = float(fault.threshold)
        set_stamp_ns(msg.fault_stamp, seconds_to_ns(fault.onset_s))
    msg.message = sup.status_message()
    return msg


class SafetyNode(ManagedNode):
    """The ``safety`` node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__('safety')
        self._declare_parameters()
        self._sup: SafetySupervisor | None = None

    def configure_node(self) -> None:
        values = {name: self.get_parameter(name).value for name in _PARAMETERS}
        self._geom = load_geometry(values['geometry_file'])
        self._params = {k: v for k, v in values.items() if k not in _NODE_ONLY}
        for key in ('watchdog_check_period_s', 'diagnostics_period_s'):
            if not values[key] > 0.0:
                raise ValueError(f'{self.get_name()}: parameter {key}={values[key]!r} must be '
                                 'positive')
        self._warn_ratio = float(values['diagnostics_warn_ratio'])
        if not 0.0 < self._warn_ratio <= 1.0:
            raise ValueError(f'{self.get_name()}: parameter diagnostics_warn_ratio='
                             f'{self._warn_ratio!r} must be in (0, 1]')
        self._diag_period_s = float(values['diagnostics_period_s'])
        self._sup = SafetySupervisor(supervisor_config(values, self._geom))
        self.on_set_parameters(self._on_set_parameters)

        self._vent_pub = self.create_publisher(VentCommand, topics.VENT, qos.LATCHED)
        self._status_pub = self.create_publisher(SafetyStatus, topics.SAFETY_STATUS, qos.LATCHED)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.EVENTS)
        # The 500 Hz streams go without QoS event handlers: each one is a waitable the
        # executor scans on every wake-up (a third of this node's CPU at 500 Hz). An
        # incompatible publisher still shows: its stream is "never received" and arming is
        # refused naming it.
        self._hb_pub = self.create_publisher(Heartbeat, topics.SAFETY_HEARTBEAT, qos.LOOP_WRITER,
                                             event_callbacks=PublisherEventCallbacks(
                                                 use_default_callbacks=False))
        self.require_output(self._hb_pub, 'the plant (its dead-man)')
        self._heartbeat = Heartbeat()
        self._heartbeat.header.frame_id = ''
        self._heartbeat.node = self.get_fully_qualified_name()
        self._vent_msg = VentCommand()
        self._last_vent_ns = -1

        watched = self._sup.config.watched_streams
        handlers = {
            'cylinder_states': (CylinderStates, topics.CYLINDER_STATES, self._on_cylinder_states),
            'kinematic_state': (KinematicState, topics.KINEMATIC_STATE, self._on_kinematic_state),
            'controller_status': (ControllerStatus, topics.CONTROLLER_STATUS,
                                  self._on_controller_status),
            'gait_phase': (GaitPhase, topics.GAIT_PHASE, self._on_gait_phase),
        }
        self._topic_of = {name: handlers[name][1] for name in STREAMS}
        # Activation waits for every watched stream but the controller's: the controller closes
        # the loop and comes up after this node (its status only flows once it is active).
        self._subs = {name: self.add_input(
            t, topic, cb, qos.LOOP, required=name != 'controller_status',
            event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
            for name, (t, topic, cb) in handlers.items() if name in watched}
        self._handlers = {name: handlers[name][2] for name in self._subs}

        self.create_service(Trigger, topics.SAFETY_RESET, self._on_reset)
        self.create_service(Trigger, topics.OPERATOR_VENT,
                            lambda req, res: self._on_switch('operator_vent', res))
        self.create_service(Trigger, topics.PATIENT_VENT,
                            lambda req, res: self._on_switch('patient_vent', res))
        self._plant_reset = self.create_client(Trigger, topics.PLANT_RESET_VENT)
        self._reset_generation = 0

        # Stream ages on the node clock. Sim time: checked on every /clock tick the node's
        # time source applies (a jump callback: no second /clock subscription), so detection
        # is exactly the timeout in lockstep; a sim-time timer would fire once per burst of
        # ticks when the node lags. Realtime: a wall-clock timer.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._jump = None
        if self._use_sim_time():
            self._jump = self.get_clock().create_jump_callback(
                JumpThreshold(min_forward=Duration(nanoseconds=1), min_backward=None,
                              on_clock_change=False),
                post_callback=self._on_clock_tick)
        else:
            self.create_timer(values['watchdog_check_period_s'], self._on_watchdog_timer,
                              clock=self._steady)
        self.create_timer(values['diagnostics_period_s'], self._on_diagnostics_timer,
                          clock=self._steady)

        self._writers = SingleWriterWatch(self, _SINGLE_WRITER_TOPICS)
        self.create_timer(_WRITER_CHECK_PERIOD_S, self._check_writers, clock=self._steady)

        self._published_version = -1
        self._fault_active = True
        self._last_vent_resend_s = -math.inf
        self.get_logger().info(
            f'safety node configured, VENTED; watching {", ".join(watched)} with timeouts '
            f'{list(self._sup.config.watchdog_timeout_s)} s '
            f'({"sim" if self._use_sim_time() else "system"} time)')

    def activate_node(self) -> None:
        self._publish_vent(True, self._sup.vent_reason or 'start-up', self._sup.now_s
                           if math.isfinite(self._sup.now_s) else 0.0)
        self._publish_status()

    def deactivate_node(self) -> None:
        # An inactive safety node judges nothing: the workcell must not stay armed under it.
        sup = self._sup
        if sup is not None and sup.state is SafetyState.ARMED:
            sup.manual_vent('operator_vent', sup.now_s)
            if self.context.ok():
                self._publish_vent(True, 'safety node deactivated', sup.now_s)
                self._publish_status()
            self.get_logger().warning('deactivated while armed: vented')

    def cleanup_node(self) -> None:
        if self._jump is not None:
            self._jump.unregister()
            self._jump = None
        self._sup = None

    # -- parameters --
    def _declare_parameters(self) -> dict[str, Any]:
        values = {}
        for name, (default, description, read_only) in _PARAMETERS.items():
            desc = ParameterDescriptor(description=description, read_only=read_only)
            try:
                values[name] = self.declare_parameter(name, default, desc).value
            except InvalidParameterTypeException as exc:
                kind = type(default).__name__
                raise ValueError(f'{self.get_name()}: parameter {name} must be a {kind} like '
                                 f'{default!r} ({exc})') from exc
        return values

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        candidate = dict(self._params)
        for p in params:
            if p.name in candidate:
                candidate[p.name] = p.value
        try:
            cfg = SafetyConfig.from_mapping(candidate, self._geom)
            self._sup.reconfigure(cfg)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._params = candidate
        self.get_logger().info('safety thresholds updated: '
                               + ', '.join(f'{p.name}={p.value}' for p in params))
        return SetParametersResult(successful=True)

    def _use_sim_time(self) -> bool:
        return bool(self.get_parameter('use_sim_time').value)

    # -- time --
    def _now_s(self) -> float:
        """Node-clock time, never behind the newest sample seen (clock and data race)."""
        return max(self.get_clock().now().nanoseconds * 1e-9, self._sup.now_s)

    # -- the loop streams (hot path: no formatting, no logging unless something trips) --
    def _on_cylinder_states(self, msg: CylinderStates) -> None:
        t = stamp_s(msg.header.stamp)
        sup = self._sup
        if sup.on_cylinder_states(t, msg.length_m, msg.pressure_a_pa, msg.pressure_b_pa,
                                  msg.supply_pressure_pa, msg.vented, time.monotonic(),
                                  msg.missed_cycles):
            self._vent_now(t)
        elif sup.plant_ignores_vent.active and t - self._last_vent_resend_s >= \
                sup.config.plant_vent_grace_s:
            # The plant does not follow the latched vent: say it again (throttled).
            self._last_vent_resend_s = t
            self._publish_vent(True, sup.vent_reason or 'vented', t)
            self.get_logger().error(sup.plant_ignores_vent.describe(),
                                    throttle_duration_sec=1.0)
        hb = self._heartbeat
        hb.header.stamp = msg.header.stamp
        hb.step = msg.step
        self._hb_pub.publish(hb)
        if sup.version != self._published_version:
            self._publish_status()

    def _on_kinematic_state(self, msg: KinematicState) -> None:
        t = stamp_s(msg.header.stamp)
        if self._sup.on_kinematic_state(t, msg.position, msg.velocity,
                                        msg.redundancy_residual_m, msg.valid, time.monotonic()):
            self._vent_now(t)
        if self._sup.version != self._published_version:
            self._publish_status()

    def _on_controller_status(self, msg: ControllerStatus) -> None:
        t = stamp_s(msg.header.stamp)
        if self._sup.on_controller_status(t, msg.mode != MODE_SAFE, msg.force_error_n,
                                          time.monotonic()):
            self._vent_now(t)
        if self._sup.version != self._published_version:
            self._publish_status()

    def _on_gait_phase(self, msg: GaitPhase) -> None:
        t = stamp_s(msg.header.stamp)
        # Without a reference the phase numbers are undefined; only a replay must be finite.
        values = (msg.t_est, msg.t_rep, msg.error, msg.speed) if msg.replaying else ()
        if self._sup.on_gait_phase(t, values, time.monotonic()):
            self._vent_now(t)
        if self._sup.version != self._published_version:
            self._publish_status()

    def _on_clock_tick(self, jump: Any) -> None:
        if not self.active:
            return
        try:
            # The time source keeps only the newest tick, so when this node lags, the tick is
            # ahead of samples still queued here: take those first, or a stream that is merely
            # waiting in our own queue would look stale.
            self._drain_queues()
            self._check_watchdogs(self.get_clock().now().nanoseconds * 1e-9)
        except Exception as exc:  # noqa: BLE001 - never break the time source's callback chain
            self.get_logger().error(f'watchdog check failed: {exc!r}', throttle_duration_sec=1.0)

    def _drain_queues(self, limit: int = 20) -> None:
        """Process the samples already queued on the watched streams (bounded).

        One sample of each stream per round, in the loop's order (as the executor takes them),
        so the streams stay aligned: draining one stream ahead of the others would make those
        look stale to the in-loop watchdog.
        """
        takers = []
        for name, sub in self._subs.items():
            take = taker(sub)
            if take is None:        # another rclpy: the executor will deliver them
                return
            takers.append((take, self._handlers[name]))
        for _ in range(limit):
            taken_any = False
            for take, handler in takers:
                msg = take()
                if msg is not None:
                    handler(msg)
                    taken_any = True
            if not taken_any:
                return

    def _on_watchdog_timer(self) -> None:
        if not self.active:
            return
        self._check_watchdogs(self.get_clock().now().nanoseconds * 1e-9)

    def _check_watchdogs(self, now: float) -> None:
        if self._sup.check_watchdogs(now):
            self._vent_now(self._sup.now_s)
        if self._sup.version != self._published_version:
            self._publish_status()

    # -- venting --
    def _vent_now(self, t: float) -> None:
        """A monitor tripped while armed: vent first, then tell everyone why."""
        fault = self._sup.latched
        self._publish_vent(True, fault.name if fault else self._sup.vent_reason, t)
        self._publish_status()
        if fault is not None:
            self.get_logger().error(f'VENT: {fault.message}')

    def _publish_vent(self, vent: bool, reason: str, t: float) -> None:
        if vent:
            # Also said by every heartbeat from now on: the plant steps on the heartbeat, so in
            # lockstep it vents on the very step, whatever order the two topics arrive in.
            self._heartbeat.vents += 1
        self._last_vent_ns = fill_vent(self._vent_msg, vent, reason, t, self._last_vent_ns,
                                       self._heartbeat.vents)
        self._vent_pub.publish(self._vent_msg)

    def _publish_status(self) -> None:
        sup = self._sup
        msg = status_message(sup)
        self._fault_active = msg.fault_active
        self._status_pub.publish(msg)
        self._published_version = sup.version

    # -- services --
    def _on_switch(self, switch: str, response: Trigger.Response) -> Trigger.Response:
        now = self._now_s()
        self._sup.manual_vent(switch, now)
        # Vent at once even if already vented: the switch must never depend on our state.
        self._publish_vent(True, switch, now)
        self._publish_status()
        self.get_logger().warning(f'VENT: {switch} pressed')
        response.success = True
        fault = self._sup.latched
        response.message = (f'vented by {switch}' if fault is None or fault.name == switch
                            else f'vented ({switch} pressed; first fault {fault.name} latched)')
        return response

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.active:
            response.success = False
            response.message = f'reset refused: the safety node is {self.lifecycle_state}'
            return response
        was_armed = self._sup.state is SafetyState.ARMED
        ok, message = self._sup.try_reset(self._now_s(), time.monotonic())
        response.success = ok
        if ok and not was_armed:
            now = self._sup.now_s
            self._reset_generation += 1
            self._publish_vent(False, 'reset', now)
            if self._plant_reset.service_is_ready():
                future = self._plant_reset.call_async(Trigger.Request())
                gen = self._reset_generation
                future.add_done_callback(lambda f: self._on_plant_reset_done(f, gen))
                message += f'; plant re-arm requested ({topics.PLANT_RESET_VENT})'
            else:
                self._sup.plant_reset_done(True, '', now)
                message += (f'; {topics.PLANT_RESET_VENT} not available, the plant must follow '
                            'vent=false')
            self._publish_status()
            self.get_logger().info(f'ARMED ({message})')
        elif not ok:
            self.get_logger().warning(message, throttle_duration_sec=1.0)
        response.message = message
        return response

    def _on_plant_reset_done(self, future: Any, generation: int) -> None:
        if generation != self._reset_generation or self._sup.state is not SafetyState.ARMED:
            return
        try:
            result = future.result()
            success, text = bool(result.success), result.message
        except Exception as exc:  # noqa: BLE001 - the call itself failed: treat as a refusal
            success, text = False, f'call failed: {exc}'
        if self._sup.plant_reset_done(success, text, self._now_s()):
            self._vent_now(self._sup.now_s)

    # -- one writer per command stream (wall-clock timer, 10 Hz) --
    def _check_writers(self) -> None:
        problems = self._writers.problems()
        most = max((len(self._writers.writers(t)) for t in _SINGLE_WRITER_TOPICS), default=0) \
            if problems else 1
        if self._sup.on_writers(self._now_s(), problems, most):
            self._vent_now(self._sup.now_s)
        if self.active and self._sup.version != self._published_version:
            self._publish_status()

    # -- diagnostics (wall-clock timer, a few Hz) --
    def _on_diagnostics_timer(self) -> None:
        if not self.active:
            return
        sup = self._sup
        active = bool(sup.blocking_reasons())
        if active != self._fault_active or sup.version != self._published_version:
            self._publish_status()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        latched = sup.latched.name if sup.latched is not None else ''
        summary = DiagnosticStatus(
            level=DiagnosticStatus.ERROR if sup.state is SafetyState.VENTED else DiagnosticStatus.OK,
            name='safety: state', hardware_id=_HARDWARE_ID,
            message=('ARMED' if sup.state is SafetyState.ARMED else 'VENTED') + (
                f' ({latched})' if latched else ''))
        summary.values = [KeyValue(key='fault_active', value=str(active)),
                          KeyValue(key='fault_name', value=latched),
                          KeyValue(key='message', value=sup.status_message())]
        arr.status.append(summary)
        for mon in sup.monitors:
            arr.status.append(self._monitor_status(mon, latched))
        self._diag_pub.publish(arr)

    def _monitor_status(self, mon: Monitor, latched: str) -> DiagnosticStatus:
        st = DiagnosticStatus(name=f'safety: {mon.name}', hardware_id=_HARDWARE_ID)
        # Read every period (it starts the next interval), whatever the level shown.
        near = (mon.approach(self._warn_ratio, self._diag_period_s)
                if isinstance(mon, LimitMonitor) else '')
        if not mon.enabled:
            st.level, st.message = DiagnosticStatus.STALE, f'disabled: {mon.description}'
        elif isinstance(mon, WatchdogMonitor) and not self._sup.streams[mon.stream].received:
            st.level = DiagnosticStatus.STALE
            st.message = (f'no {self._topic_of[mon.stream]} received yet '
                          f'({STREAM_SOURCE[mon.stream]})')
        elif mon.holds or mon.name == latched:
            st.level, st.message = DiagnosticStatus.ERROR, mon.describe()
        elif mon.counter_s > 0.0:
            st.level, st.message = DiagnosticStatus.WARN, mon.describe()
        elif near:
            st.level, st.message = DiagnosticStatus.WARN, near
            self.get_logger().warning(f'near a vent: {near}', throttle_duration_sec=2.0)
        elif not mon.evaluated:
            st.level, st.message = DiagnosticStatus.OK, f'not triggered: {mon.description}'
        else:
            st.level, st.message = DiagnosticStatus.OK, mon.describe()
        st.values = [KeyValue(key='value', value=f'{mon.value:.6g}'),
                     KeyValue(key='threshold', value=f'{mon.threshold:.6g}'),
                     KeyValue(key='unit', value=mon.unit),
                     KeyValue(key='window_s', value=f'{mon.window_s:.6g}'),
                     KeyValue(key='element', value=mon.label),
                     KeyValue(key='trips', value=str(mon.trips)),
                     KeyValue(key='peak_ratio', value=f'{mon.peak_ratio:.4g}'),
                     KeyValue(key='latched', value=str(mon.name == latched))]
        return st


def main() -> int:
    return run_node(SafetyNode)


if __name__ == '__main__':
    raise SystemExit(main())
