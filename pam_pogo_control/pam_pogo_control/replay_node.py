"""Replay node (``ros2 run pam_pogo_control replay``): teach-and-replay and the mode manager.

Owns the teach buffer and the mean trajectory, estimates the gait phase (eq. (2)) every cycle,
runs the replay timer (eqs. (3)-(6)) or the footswitch baseline (section II.D), and publishes the
reference x_d(T_rep) for the controller one plant step ahead (docs/ARCHITECTURE.md, "Time").
The mode manager and the per-step policy are :class:`pam_pogo_core.replay.ReplayManager` (also
run by the in-process runner), the algorithms :mod:`pam_pogo_core.phase`; this node converts
messages, logs and publishes. Requests on /replay/set_mode that are unknown, malformed, unsafe,
or made while vented are refused with a reason and change nothing (modes: the manager's
docstring).
"""
from __future__ import annotations

import time

import numpy as np
from pam_pogo_msgs.msg import (AssistState, Footswitches, GaitPhase, KinematicState,
                               MeanTrajectory, ModeState, ReferenceState, SafetyStatus)
from pam_pogo_msgs.srv import FilePath, SetMode
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.srv import GetParameters
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import qos_profile_parameter_events

from pam_pogo_common import params, qos
from pam_pogo_common.executor import taker
from pam_pogo_common.lifecycle import ManagedNode
from pam_pogo_common.node_main import run_node
from pam_pogo_core import assist, phase, replay, topics
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import N_TASK, load_geometry
from pam_pogo_core.safety import config_from_file as safety_config_from_file
from pam_pogo_core.timing import SAMPLE_PERIOD_NS, SAMPLE_PERIOD_S, set_stamp_ns, stamp_ns, stamp_s
# How often the node asks the safety node for its limits after it armed, and for how long.
_SAFETY_QUERY_PERIOD_S = 0.5
_SAFETY_QUERY_TRIES = 20
_ESTIMATOR_CODE = {'state': GaitPhase.ESTIMATOR_STATE, 'footswitch': GaitPhase.ESTIMATOR_FOOTSWITCH,
                   'anchored': GaitPhase.ESTIMATOR_ANCHORED}


def _window(value):
    v = list(value)
    if len(v) != 2 or not 0 < v[0] < 1 < v[1]:
        return 'must be [low, high] with 0 < low < 1 < high (multiples of T0)'
    return None


def _flags(value) -> str | None:
    v = list(value)
    if len(v) != N_TASK:
        return f'must have {N_TASK} flags (one per task axis)'
    return None if any(bool(x) for x in v) else 'needs at least one true flag'


def _weights(value) -> str | None:
    reason = params.floats(phase.N_STATE, lo=0.0)(value)
    if reason is None and not any(float(v) > 0 for v in value):
        reason = 'needs at least one positive weight'
    return reason


# The validated parameters and their rules (the node's, and the in-process runner's).
PARAMETER_RULES: dict[str, params.Validator] = {
    'sample_period_s': params.sample_period,
    'feedback_gain': params.non_negative,
    'min_speed_ratio': params.in_range(0.0, 1.0, open_hi=True),
    'max_speed_ratio': params.in_range(1.0, open_lo=True),
    'weights': _weights,
    'reference_samples': params.integer(phase.MIN_SAMPLES),
    'teach_min_cycles': params.integer(2),
    'teach_min_period_s': params.positive,
    'teach_max_period_s': params.positive,
    'teach_max_period_cv': params.positive,
    'teach_period_outlier': params.positive,
    'teach_max_shape_error': params.positive,
    'teach_max_outlier_fraction': params.in_range(0.0, 1.0),
    'teach_min_lateral_amplitude_m': params.positive,
    'teach_max_duration_s': params.positive,
    'footswitch_gain': params.in_range(0.0, 1.0, open_lo=True),
    'footswitch_lead_lag': params.in_range(0.0, 1.0, open_hi=True),
    'footswitch_period_window': _window,
    'anchor_gain': params.in_range(0.0, 1.0, open_lo=True),
    'heel_debounce_s': params.in_range(0.0, phase.MAX_HEEL_DEBOUNCE_S),
    'anchor_lead': params.in_range(0.0, phase.MAX_ANCHOR_LEAN, open_hi=True),
    'anchor_trail': params.in_range(0.0, phase.MAX_ANCHOR_LEAN, open_hi=True),
    'shaping_ramp_s': params.in_range(0.0, 10.0),
    'max_amplitude_scale': params.positive,
    'max_offset_m': params.non_negative,
    'max_offset_rad': params.non_negative,
    'safety_file': params.loadable(safety_config_from_file),
    'reference_velocity_fraction': params.in_range(0.0, 1.0, open_lo=True),
    'max_gain_scale': params.in_range(0.0, 10.0, open_lo=True),
    'gain_schedules_file': params.loadable(assist.load_schedules),
    'assist_forgetting': params.in_range(0.0, 1.0, open_lo=True),
    'assist_error_gain': params.non_negative,
    'assist_error_tolerance': params.non_negative,
    'assist_initial_level': params.non_negative,
    'assist_min_level': params.non_negative,
    'assist_max_level': params.non_negative,
    'assist_axes': _flags,
}


def fill_phase_and_reference(out: replay.ReplayStep, stamp, k: int, ph: GaitPhase,
                             ref: ReferenceState) -> None:
    """The manager's answer to sample k into the gait phase of k and the reference of k + 1
    (stamped one plant step later); also used by the in-process runner."""
    ph.header.stamp = stamp
    ph.step = k
    ph.estimator = _ESTIMATOR_CODE[out.estimator]
    ph.sync = out.sync
    ph.replaying = out.replaying
    ph.t_est = out.t_est
    ph.t_rep = out.t_rep
    ph.error = out.error
    ph.speed = out.speed
    ph.nominal_speed = out.nominal_speed
    ph.match_distance = out.match_distance
    set_stamp_ns(ref.header.stamp, stamp_ns(stamp) + SAMPLE_PERIOD_NS)
    ref.step = k + 1
    ref.position = out.position
    ref.velocity = out.velocity
    ref.replay_time = out.replay_time
    ref.pam_active = out.pam_active
    ref.pogo_active = out.pogo_active
    ref.gain_scale_p = out.gain_scale_p
    ref.gain_scale_d = out.gain_scale_d


def assist_message(st: replay.AssistState, m: AssistState | None = None) -> AssistState:
    """The manager's assistance at a cycle boundary as a /pam/assist message (stamped with the
    boundary's sim time); also used by the in-process runner."""
    m = m if m is not None else AssistState()
    set_stamp_ns(m.header.stamp, int(round(st.t * 1e9)))
    m.cycle = int(st.cycle)
    m.samples = int(st.samples)
    m.assist = st.assist
    m.level = st.level.astype(float)
    m.mean_level = float(st.mean_level)
    m.error = st.error.astype(float)
    m.pattern_error = float(st.pattern_error)
    table = st.schedule.table()
    m.gain_schedule = table['name']
    m.schedule_origin = table['origin']
    m.schedule_phases = table['phases']
    m.schedule_p = table['p']
    m.schedule_d = table['d']
    return m


class ReplayNode(ManagedNode):
    """Message adapter of :class:`pam_pogo_core.replay.ReplayManager`."""

    def __init__(self) -> None:
        super().__init__('replay')
        self._declare_parameters()

    def configure_node(self) -> None:
        self._validate_parameters()
        self._ref_msg = ReferenceState()
        self._ref_msg.header.frame_id = 'pam_base'
        self._phase_msg = GaitPhase()

        # The 500 Hz streams go without QoS event handlers: each is a waitable the executor
        # scans on every wake-up, a large share of this node's CPU at 500 Hz.
        quiet_pub = PublisherEventCallbacks(use_default_callbacks=False)
        quiet_sub = SubscriptionEventCallbacks(use_default_callbacks=False)
        self.pub_reference = self.create_publisher(ReferenceState, topics.REFERENCE, qos.LOOP_WRITER,
                                                   event_callbacks=quiet_pub)
        self.pub_phase = self.create_publisher(GaitPhase, topics.GAIT_PHASE, qos.LOOP_WRITER,
                                               event_callbacks=quiet_pub)
        self.pub_mode = self.create_publisher(ModeState, topics.MODE, qos.LATCHED)
        self.pub_mean = self.create_publisher(MeanTrajectory, topics.MEAN_TRAJECTORY, qos.LATCHED)
        self.pub_assist = self.create_publisher(AssistState, topics.ASSIST, qos.EVENTS)
        # What the safety node vents at: from the file it is started with until the safety
        # node itself says (its parameters when it arms, then every change it accepts); a bad
        # start-up reference refuses to start (run_node prints the reason, exit 2).
        self._safety = safety_config_from_file(str(self._p('safety_file')))
        self.manager = replay.manager_from_params(load_geometry(), self._values(),
                                                  safety=self._safety,
                                                  on_mean=self._publish_mean,
                                                  on_assist=self._publish_assist)
        # The safety node comes up after this one (it watches the gait phase): its latched
        # status is followed, not waited for; the graph is vented until it says otherwise.
        self.add_input(SafetyStatus, topics.SAFETY_STATUS, self._on_safety, qos.LATCHED,
                       required=False)
        self.add_input(KinematicState, topics.KINEMATIC_STATE, self._on_state, qos.LOOP,
                       event_callbacks=quiet_sub)
        fs_sub = self.add_input(Footswitches, topics.FOOTSWITCHES, self._on_footswitches,
                                qos.LOOP, event_callbacks=quiet_sub)
        self._take_footswitches = taker(fs_sub)
        self.create_service(SetMode, topics.SET_MODE, self._on_set_mode)
        self.create_service(FilePath, topics.SAVE_REFERENCE, self._on_save)
        self.create_service(FilePath, topics.LOAD_REFERENCE, self._on_load)
        self._follow_safety_node()
        ref_file = str(self._p('reference_file'))
        self.get_logger().info(
            f'replay configured: K={self._p("feedback_gain")}, reference '
            f'{"loaded from " + ref_file if ref_file else "none (teach or load one)"}')

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        self._names: list[str] = []

        def d(node, name, *args, **kw):
            self._names.append(name)
            return params.declare(node, name, *args, **kw)
        d(self, 'sample_period_s', SAMPLE_PERIOD_S, 'Plant step period [s]; the reference is '
          'computed one step ahead', read_only=True)
        d(self, 'feedback_gain', 2.5, 'K of eqs. (4)-(6): u = f0 + K e [1/s per unit phase]')
        d(self, 'min_speed_ratio', 0.0, 'Lower saturation of the replay speed u as a fraction of '
          'f0 (>= 0: the timer never runs backwards)')
        d(self, 'max_speed_ratio', 2.0, 'Upper saturation of u as a fraction of f0 (> 1)')
        d(self, 'weights', [1.0] * phase.N_STATE, 'W of eq. (2): 18 weights, the 9 positions '
          'then the 9 velocities (uniform in the paper)')
        d(self, 'reference_samples', 1000, 'Samples N of the taught mean cycle')
        d(self, 'teach_min_cycles', 5, 'Fewest regular gait cycles a teach must contain')
        d(self, 'teach_min_period_s', 0.5, 'Shortest plausible gait cycle [s]')
        d(self, 'teach_max_period_s', 3.0, 'Longest plausible gait cycle [s]')
        d(self, 'teach_max_period_cv', 0.15, 'Largest coefficient of variation of the cycle '
          'periods of a teach')
        d(self, 'teach_period_outlier', 0.3, 'A cycle whose period differs from the median by '
          'more than this fraction is dropped (a stumble)')
        d(self, 'teach_max_shape_error', 0.5, 'A cycle whose RMS shape deviation (relative to '
          'each signal\'s half-range) exceeds this is dropped')
        d(self, 'teach_max_outlier_fraction', 0.34, 'More dropped cycles than this fraction '
          'rejects the teach as irregular')
        d(self, 'teach_min_lateral_amplitude_m', 0.003, 'Smallest lateral half-range that is '
          'a gait [m]')
        d(self, 'teach_max_duration_s', 600.0, 'Longest teach recording kept [s]', read_only=True)
        d(self, 'footswitch_gain', 1.0, 'Footswitch baseline: fraction of the speed difference '
          'corrected per stride (section II.D)')
        d(self, 'footswitch_lead_lag', 0.05, 'Footswitch baseline: the small lead/lag constant, '
          'as a fraction of f0')
        d(self, 'footswitch_period_window', [0.5, 2.0], 'Footswitch baseline: plausible stride '
          'period [low, high] as multiples of T0; others are ignored')
        d(self, 'anchor_gain', 1.0, 'Estimator "anchored": fraction of each new stride period '
          '(between right heel strikes) taken into the walker\'s period')
        d(self, 'heel_debounce_s', 0.08, 'Estimator "anchored": shortest open time before and '
          'closed time after a right heel strike [s] (shorter chatter is no strike)')
        d(self, 'anchor_lead', 0.0, 'Estimator "anchored": how far ahead of the heel-anchored '
          'phase eq. (2)\'s estimate may be at a heel strike, and at the one before, for the '
          'stride to be eq. (2)\'s (beyond: kept within this of the heel for the stride) '
          '[cycles, 0-0.5; lead and trail 0: the heel-anchored phase alone]')
        d(self, 'anchor_trail', 0.0, 'Estimator "anchored": how far behind the heel-anchored '
          'phase eq. (2)\'s estimate may be at a heel strike, and at the one before, for the '
          'stride to be eq. (2)\'s [cycles, 0-0.5; 0: a stride that starts behind is kept from '
          'behind the heel]')
        d(self, 'shaping_ramp_s', 1.0, 'A running replay\'s new amplitude_scale / offset is '
          'blended in, and a new reference (the legs\' teach) faded in, over this long [s, '
          '0-10; 0: at once], so the reference and the PD force do not step')
        d(self, 'max_amplitude_scale', 2.0, 'Largest per-axis amplitude scale accepted')
        d(self, 'max_offset_m', 0.05, 'Largest offset accepted on a length axis [m]')
        d(self, 'max_offset_rad', 0.2, 'Largest offset accepted on an angle axis [rad]')
        d(self, 'check_workspace', True, 'Refuse a scale/offset that drives the reference past '
          'the hard stops or a cylinder stroke')
        d(self, 'safety_file', 'safety.yaml', 'The safety node\'s parameters file: SetMode '
          'refuses a shaped reference beyond its hard-stop and over-speed limits, the replay '
          'timer\'s top speed is lowered to keep the reference inside them', read_only=True)
        d(self, 'safety_node', 'safety', 'The safety node whose over-speed and hard-stop limits '
          'the shaping follows at run time (its parameters when it arms, then its parameter '
          'events; relative to this node\'s namespace); "" for safety_file alone',
          read_only=True)
        d(self, 'reference_velocity_fraction', 1.0, 'Fraction of the safety node\'s over-speed '
          'limits a replayed reference may reach, in (0, 1]', read_only=True)
        d(self, 'reference_file', '', 'Mean-trajectory .npz loaded at start-up ("" for none)',
          read_only=True)
        d(self, 'max_gain_scale', 3.0, 'Ceiling of gain schedule x assistance level, relative '
          'to the controller\'s configured gains; SetMode refuses a schedule that can exceed it')
        d(self, 'gain_schedules_file', 'gain_schedules.yaml', 'The gain schedules SetMode\'s '
          'gain_schedule names (pam_pogo_core.assist)', read_only=True)
        d(self, 'assist_forgetting', 0.9, 'Assist-as-needed forgetting factor f per replay '
          'cycle, in (0, 1]')
        d(self, 'assist_error_gain', 1.0, 'Assist-as-needed error gain g per unit relative '
          'tracking error')
        d(self, 'assist_error_tolerance', 0.03, 'Assist-as-needed dead zone: relative shape '
          'error that needs no help (a person\'s own cycle-to-cycle variability)')
        d(self, 'assist_initial_level', 1.0, 'Assistance level a replay starts at (and returns '
          'to on a vent) [gain multiplier]')
        d(self, 'assist_min_level', 0.0, 'Lowest assistance level')
        d(self, 'assist_max_level', 2.0, 'Highest assistance level')
        d(self, 'assist_axes', [False, True, False, True, True, True, True, True, True],
          'Task axes whose level adapts (x, y, z, rotation, obliquity, left hip, left knee, '
          'right hip, right knee)')

    def _validate_parameters(self) -> None:
        self._rules = PARAMETER_RULES
        params.validate_startup(self, self._rules)
        try:
            replay.teach_config(self._values())   # cross-checks (min < max period) at start-up
        except ValueError as exc:
            raise ValueError(f'{self.get_name()}: teach parameters: {exc}') from exc
        self.on_set_parameters(self._on_set_parameters)

    def activate_node(self) -> None:
        if self.manager.mean is not None:
            self._publish_mean(self.manager.mean)
        self._publish_mode()

    def deactivate_node(self) -> None:
        if self.manager.recording is not None:
            self.get_logger().warning('deactivated: the teach recording is discarded')
        self.manager.deactivate()
        if self.context.ok():
            self._publish_mode(final=True)     # the latched mode says so

    def cleanup_node(self) -> None:
        self.manager = None

    def _values(self, override: dict | None = None) -> dict:
        """Every parameter's value, ``override`` (values about to be set) taking precedence."""
        values = {name: self._p(name) for name in self._names}
        values.update(override or {})
        return values

    def _on_set_parameters(self, changed: list):
        result = params.make_validator(self._rules)(changed)
        if not result.successful:
            return result
        # The callback runs before the values are stored: build from the new values.
        values = self._values({p.name: p.value for p in changed})
        if not float(values['teach_min_period_s']) < float(values['teach_max_period_s']):
            result.successful = False
            result.reason = 'teach_min_period_s must be below teach_max_period_s'
            return result
        try:
            teach = replay.teach_config(values)
            aan = replay.assist_settings(values)
            limits = replay.shaping_limits(values, self._safety)
            why = self.manager.assist_limits_problem(limits, aan)
            if why:
                raise ValueError(why)
            self.manager.replace_settings(replay.replay_settings(values))
        except (ValueError, ConfigError) as exc:
            result.successful = False
            result.reason = str(exc)
            return result
        self.manager.teach_config = teach
        self.manager.limits = limits
        self.manager.assist.replace_settings(aan)
        return result

    def _p(self, name: str):
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ hot path
    def _on_footswitches(self, msg: Footswitches) -> None:
        # Queued and consumed with the KinematicState of the same step (the manager's rule).
        self.manager.add_footswitch(int(msg.step), stamp_s(msg.header.stamp), bool(msg.right))

    def _on_state(self, msg: KinematicState) -> None:
        # Footswitch samples already delivered but not yet dispatched are taken here: one
        # executor callback per plant step instead of two.
        take = self._take_footswitches
        if take is not None:
            while (m := take()) is not None:
                self._on_footswitches(m)
        k = int(msg.step)
        stamp = msg.header.stamp
        t = stamp_s(stamp)
        mgr = self.manager
        overflowed = mgr.teach_overflowed
        if not mgr.step(k, t, msg.position, msg.velocity, bool(msg.valid)):
            # The plant re-publishes sample k until the graph is up: answer it again, unchanged,
            # the gait phase too. A reader that matched after the first answer (the safety node
            # activates after this node and waits for a gait phase) gets it from a re-publish;
            # the plant does not step again before the whole loop is up.
            self.pub_reference.publish(self._ref_msg)
            self.pub_phase.publish(self._phase_msg)
            return
        if mgr.teach_overflowed and not overflowed:
            self.get_logger().warning('teach buffer full: later samples are not recorded')
        fill_phase_and_reference(mgr.out, stamp, k, self._phase_msg, self._ref_msg)
        self.pub_reference.publish(self._ref_msg)
        self.pub_phase.publish(self._phase_msg)

    # ------------------------------------------------------------------ safety
    def _on_safety(self, msg: SafetyStatus) -> None:
        armed = int(msg.state) == SafetyStatus.STATE_ARMED
        if self.manager.on_safety(armed, msg.fault_name or msg.message):
            if armed:
                self.get_logger().info(self.manager.message)
                self._ask_safety_limits()
            else:
                self.get_logger().warning(self.manager.message)
            self._publish_mode()

    # The safety node's limits are its run-time parameters (``ros2 param set /safety ...``, or
    # a launch that overrides its file): SetMode checks a shaped reference against them and
    # the replay timer's top speed keeps a running replay inside them, so they are followed
    # from the node itself: its values are read each time it arms (a safety node started
    # before or after this one, or restarted, arms before any replay), and every change it
    # accepts arrives on /parameter_events.
    def _follow_safety_node(self) -> None:
        name = str(self._p('safety_node')).strip()
        self._safety_node = ''
        if not name:
            return
        if not name.startswith('/'):
            ns = self.get_namespace().rstrip('/')
            name = f'{ns}/{name}'
        self._safety_node = name
        self._safety_events = 0            # limit changes heard since configure
        self._safety_query = None          # (future, _safety_events, sent at) pending
        self._safety_tries = 0
        self.create_subscription(ParameterEvent, '/parameter_events', self._on_parameter_event,
                                 qos_profile_parameter_events,
                                 event_callbacks=SubscriptionEventCallbacks(
                                     use_default_callbacks=False))
        self._safety_client = self.create_client(GetParameters, f'{name}/get_parameters')
        self._safety_timer = self.create_timer(_SAFETY_QUERY_PERIOD_S, self._query_safety,
                                               clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._safety_timer.cancel()

    def _ask_safety_limits(self) -> None:
        if self._safety_node:
            self._safety_tries = 0
            self._safety_query = None
            self._safety_timer.reset()
            self._query_safety()

    def _query_safety(self) -> None:
        """Ask the safety node for its limits until it answers (a server drops the response to
        a client it has not discovered yet: a request unanswered for a period is sent again)."""
        now = time.monotonic()
        if self._safety_query is not None:
            if now - self._safety_query[2] < 2 * _SAFETY_QUERY_PERIOD_S:
                return                      # an answer may be on its way
            self._safety_query = None       # lost: ask again
        if self._safety_tries >= _SAFETY_QUERY_TRIES:
            self._safety_timer.cancel()
            self.get_logger().warning(
                f'{self._safety_node} did not answer for its limits: the ones in force stay '
                f'(from {self._p("safety_file")} or the last heard), and the changes it '
                'publishes are followed')
            return
        self._safety_tries += 1
        if not self._safety_client.service_is_ready():
            return
        future = self._safety_client.call_async(
            GetParameters.Request(names=list(replay.SAFETY_SHAPING_PARAMETERS)))
        self._safety_query = (future, self._safety_events, now)
        future.add_done_callback(self._on_safety_parameters)

    def _on_safety_parameters(self, future) -> None:
        query = self._safety_query
        if query is None or query[0] is not future or self.manager is None:
            return                          # a request given up for lost, or cleaned up
        self._safety_query = None
        result = future.result()
        if result is None:
            return                          # the timer asks again
        if self._safety_events != query[1]:
            self._ask_safety_limits()       # a change came meanwhile: this answer may be older
            return
        self._safety_timer.cancel()
        names = replay.SAFETY_SHAPING_PARAMETERS
        if len(result.values) != len(names):
            # rclpy answers nothing at all when one of the names is not declared.
            self.get_logger().error(
                f'{self._safety_node} does not declare all of {", ".join(names)}: is it the '
                f'safety node? The limits in force stay (from {self._p("safety_file")} or the '
                'last heard)')
            return
        self._adopt_safety({n: parameter_value_to_python(v)
                            for n, v in zip(names, result.values)}, 'read from')

    def _on_parameter_event(self, msg: ParameterEvent) -> None:
        if msg.node != self._safety_node or self.manager is None:
            return
        values = {p.name: parameter_value_to_python(p.value)
                  for p in (*msg.new_parameters, *msg.changed_parameters)
                  if p.name in replay.SAFETY_SHAPING_PARAMETERS}
        if values:
            self._safety_events += 1
            self._adopt_safety(values, 'changed by')

    def _adopt_safety(self, values: dict, how: str) -> None:
        """Shape against the safety node's limits ``values`` (its names and values)."""
        try:
            safety = replay.safety_with(self._safety, values)
            limits = replay.shaping_limits(self._values(), safety)
        except ConfigError as exc:
            self.get_logger().error(f'limits {how} {self._safety_node} not used: {exc}')
            return
        if limits == self.manager.limits:
            return
        changed = ', '.join(f'{n}={getattr(safety, n)}' for n in replay.SAFETY_SHAPING_PARAMETERS
                            if getattr(safety, n) != getattr(self._safety, n))
        self._safety = safety
        problem = self.manager.set_limits(limits)
        self.get_logger().info(f'shaping limits {how} {self._safety_node}: {changed}')
        if problem:
            self.get_logger().warning(f'the running replay no longer fits: {problem}; the '
                                      'safety node may vent it')

    # ------------------------------------------------------------------ services
    def _on_set_mode(self, req: SetMode.Request, res: SetMode.Response) -> SetMode.Response:
        if self.active:
            ok, message = self.manager.set_mode(replay.ModeRequest(
                mode=req.mode, sync=bool(req.sync), estimator=req.estimator, pogo=bool(req.pogo),
                teach_pogo=bool(req.teach_pogo), amplitude_scale=req.amplitude_scale,
                offset=req.offset, assist=req.assist, gain_schedule=req.gain_schedule))
        else:
            ok, message = False, f'the replay node is {self.lifecycle_state}, not active'
        res.success = ok
        res.message = message
        res.mode = self.manager.mode
        if ok:
            self._publish_mode()
            self.get_logger().info(f'set_mode {req.mode}: {message}')
        else:
            self.get_logger().warning(f'set_mode {req.mode!r} refused: {message}')
        return res

    def _on_save(self, req: FilePath.Request, res: FilePath.Response) -> FilePath.Response:
        res.success, res.message = self.manager.save(req.path)
        return res

    def _on_load(self, req: FilePath.Request, res: FilePath.Response) -> FilePath.Response:
        res.success, res.message = self.manager.load(req.path)
        if res.success:
            self._publish_mode()
        return res

    # ------------------------------------------------------------------ latched outputs
    def _publish_mode(self, final: bool = False) -> None:
        if not (self.active or final):
            return
        mgr = self.manager
        m = ModeState()
        m.header.stamp = self.get_clock().now().to_msg()
        mode_message(mgr, m)
        self.pub_mode.publish(m)

    def _publish_assist(self, st: replay.AssistState) -> None:
        if self.active:
            self.pub_assist.publish(assist_message(st))

    def _publish_mean(self, mean: phase.MeanTrajectory) -> None:
        if not self.active:
            return
        m = mean_message(mean)
        m.header.stamp = self.get_clock().now().to_msg()
        self.pub_mean.publish(m)


def mode_message(mgr: replay.ReplayManager, m: ModeState | None = None) -> ModeState:
    """The manager's state as the latched /pam/mode message (header left to the caller)."""
    m = m if m is not None else ModeState()
    m.mode = mgr.mode
    m.sync = mgr.sync
    m.estimator = mgr.estimator
    m.pogo = mgr.pogo
    m.amplitude_scale = mgr.scale.astype(float)
    m.offset = mgr.offset.astype(float)
    m.reference_available = mgr.mean is not None
    m.reference_has_pogo = bool(mgr.mean is not None and mgr.mean.has_pogo)
    m.reference_period_s = float(mgr.mean.period_s) if mgr.mean is not None else 0.0
    m.assist = mgr.assist_requested
    m.gain_schedule = mgr.schedule_requested.name
    m.message = mgr.message
    return m


def mean_message(mean: phase.MeanTrajectory) -> MeanTrajectory:
    """A mean trajectory as the latched /pam/mean_trajectory message (header left to the
    caller)."""
    m = MeanTrajectory()
    m.period_s = float(mean.period_s)
    m.samples = int(mean.samples)
    m.cycles = int(mean.cycles)
    m.has_pogo = bool(mean.has_pogo)
    m.position = mean.position.ravel().tolist()
    m.velocity = mean.velocity.ravel().tolist()
    m.source = mean.source
    return m


def mean_from_message(msg: MeanTrajectory) -> phase.MeanTrajectory:
    """Turn a received MeanTrajectory message back into the core type (for tools and tests)."""
    n = int(msg.samples)
    return phase.MeanTrajectory(np.asarray(msg.position).reshape(n, N_TASK),
                                np.asarray(msg.velocity).reshape(n, N_TASK), msg.period_s,
                                cycles=msg.cycles, has_pogo=msg.has_pogo, source=msg.source)


def main() -> int:
    return run_node(ReplayNode)


if __name__ == '__main__':
    raise SystemExit(main())
