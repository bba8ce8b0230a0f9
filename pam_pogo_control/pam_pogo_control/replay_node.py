"""Replay node (``ros2 run pam_pogo_control replay``): teach-and-replay and the mode manager.

Owns the teach buffer and the mean trajectory, estimates the gait phase (eq. (2)) every cycle,
runs the replay timer (eqs. (3)-(6)) or the footswitch baseline (section II.D), and publishes the
reference x_d(T_rep) for the controller one plant step ahead (docs/ARCHITECTURE.md, "Time").
The algorithms live in :mod:`pam_pogo_core.phase`; this node converts messages and manages modes.

Modes: ``vented`` (from /safety/status; the graph starts there) -> ``backdrive`` when safety arms;
``teach`` records the 18-D state; ``replay`` drives toward the reference. Requests on
/replay/set_mode that are unknown, malformed, unsafe, or made while vented are refused with a
reason and change nothing. Any set_mode while a recording runs first turns the recording into
the new mean trajectory (refused, keeping the old reference and the recording, if the teach is
unusable); mode ``cancel`` discards a running recording instead.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
from pam_pogo_msgs.msg import (Footswitches, GaitPhase, KinematicState, MeanTrajectory, ModeState,
                               ReferenceState, SafetyStatus)
from pam_pogo_msgs.srv import FilePath, SetMode
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

from pam_pogo_common import params, qos, topics
from pam_pogo_common.executor import taker
from pam_pogo_common.lifecycle import ManagedNode
from pam_pogo_common.node_main import run_node
from pam_pogo_core import phase
from pam_pogo_core.errors import TeachError
from pam_pogo_core.geometry import N_TASK, POGO_AXES, TASK_AXIS_UNITS, load_geometry

MODES = ('vented', 'backdrive', 'teach', 'replay')
REQUESTS = ('backdrive', 'teach', 'replay', 'cancel')
_ESTIMATOR_CODE = {'state': GaitPhase.ESTIMATOR_STATE, 'footswitch': GaitPhase.ESTIMATOR_FOOTSWITCH}


def _floats(n: int, lo: float | None = None):
    def check(value):
        v = np.asarray(value, dtype=float)
        if v.shape != (n,):
            return f'must have {n} elements'
        if not np.all(np.isfinite(v)):
            return 'must be finite'
        if lo is not None and np.any(v < lo):
            return f'must be >= {lo}'
        return None
    return check


def _window(value):
    v = list(value)
    if len(v) != 2 or not 0 < v[0] < 1 < v[1]:
        return 'must be [low, high] with 0 < low < 1 < high (multiples of T0)'
    return None


def _int_at_least(lo: int):
    return lambda v: None if int(v) >= lo and float(v) == int(v) else f'must be an integer >= {lo}'


class ReplayNode(ManagedNode):
    """Mode manager, teach buffer, phase estimation and replay timer."""

    def __init__(self) -> None:
        super().__init__('replay')
        self._declare_parameters()

    def configure_node(self) -> None:
        self._validate_parameters()
        self.geometry = load_geometry()
        self.mode = 'vented'
        self.sync = True
        self.estimator = 'state'
        self.pogo = False
        self.scale = np.ones(N_TASK)
        self.offset = np.zeros(N_TASK)
        self.message = 'waiting for the safety status (the graph starts vented)'
        self.mean: phase.MeanTrajectory | None = None
        self.engine: phase.ReplayEngine | None = None
        # A running recording: None, 'teach' (backdrive teach) or 'legs' (replay + teach_pogo).
        self.recording: str | None = None
        self.record_pogo = False
        self.teach_buffer = phase.TeachBuffer(max_samples=int(
            self._p('teach_max_duration_s') / self._p('step_period_s')))
        self._fs_queue: deque = deque(maxlen=4096)
        self._fs_last_step = -1
        self._fs_right = False
        self._last_step = -1
        self._safety_state: int | None = None
        self._ref_msg = ReferenceState()
        self._ref_msg.header.frame_id = 'pam_base'
        self._phase_msg = GaitPhase()
        self._step_ns = int(round(self._p('step_period_s') * 1e9))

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

        ref_file = str(self._p('reference_file'))
        if ref_file:
            # A bad start-up reference refuses to start (run_node prints the reason, exit 2).
            self._install(phase.MeanTrajectory.load(ref_file))
        self.get_logger().info(
            f'replay configured: K={self._p("feedback_gain")}, reference '
            f'{"loaded from " + ref_file if ref_file else "none (teach or load one)"}')

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        d = params.declare
        d(self, 'step_period_s', 0.002, 'Plant step period [s]; the reference is computed one '
          'step ahead', read_only=True)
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
        d(self, 'max_amplitude_scale', 2.0, 'Largest per-axis amplitude scale accepted')
        d(self, 'max_offset_m', 0.05, 'Largest offset accepted on a length axis [m]')
        d(self, 'max_offset_rad', 0.2, 'Largest offset accepted on an angle axis [rad]')
        d(self, 'check_workspace', True, 'Refuse a scale/offset that drives the reference past '
          'the hard stops or a cylinder stroke')
        d(self, 'reference_file', '', 'Mean-trajectory .npz loaded at start-up ("" for none)',
          read_only=True)

    def _validate_parameters(self) -> None:
        self._rules = {
            'step_period_s': params.positive,
            'feedback_gain': params.non_negative,
            'min_speed_ratio': lambda v: None if 0.0 <= float(v) < 1.0 else 'must be in [0, 1)',
            'max_speed_ratio': lambda v: None if float(v) > 1.0 else 'must be > 1',
            'weights': self._check_weights,
            'reference_samples': _int_at_least(phase.MIN_SAMPLES),
            'teach_min_cycles': _int_at_least(2),
            'teach_min_period_s': params.positive,
            'teach_max_period_s': params.positive,
            'teach_max_period_cv': params.positive,
            'teach_period_outlier': params.positive,
            'teach_max_shape_error': params.positive,
            'teach_max_outlier_fraction': params.in_range(0.0, 1.0),
            'teach_min_lateral_amplitude_m': params.positive,
            'teach_max_duration_s': params.positive,
            'footswitch_gain': lambda v: None if 0.0 < float(v) <= 1.0 else 'must be in (0, 1]',
            'footswitch_lead_lag': lambda v: None if 0.0 <= float(v) < 1.0 else 'must be in [0, 1)',
            'footswitch_period_window': _window,
            'max_amplitude_scale': params.positive,
            'max_offset_m': params.non_negative,
            'max_offset_rad': params.non_negative,
        }
        params.validate_startup(self, self._rules)
        self._teach_config()  # cross-checks (min < max period) at start-up too
        self.on_set_parameters(self._on_set_parameters)

    def activate_node(self) -> None:
        if self.mean is not None:
            self._publish_mean()
        self._publish_mode()

    def deactivate_node(self) -> None:
        if self.recording is not None:
            self.get_logger().warning('deactivated: the teach recording is discarded')
        self._stop_recording()
        # No references while inactive: the controller backdrives (or is safe, vented).
        self.mode = 'backdrive' if self._safety_state == SafetyStatus.STATE_ARMED else 'vented'
        self.message = 'the replay node is inactive: no references'
        if self.context.ok():
            self._publish_mode(final=True)     # the latched mode says so

    def cleanup_node(self) -> None:
        self.mean = None
        self.engine = None

    def _check_weights(self, value) -> str | None:
        reason = _floats(phase.N_STATE, 0.0)(value)
        if reason is None and not any(float(v) > 0 for v in value):
            reason = 'needs at least one positive weight'
        return reason

    def _on_set_parameters(self, changed: list):
        result = params.make_validator(self._rules)(changed)
        if not result.successful:
            return result
        new = {p.name: p.value for p in changed}
        lo = float(new.get('teach_min_period_s', self._p('teach_min_period_s')))
        hi = float(new.get('teach_max_period_s', self._p('teach_max_period_s')))
        if not lo < hi:
            result.successful = False
            result.reason = 'teach_min_period_s must be below teach_max_period_s'
            return result
        if self.engine is not None and self.mean is not None:
            # The callback runs before the values are stored: build from the new values.
            try:
                engine = phase.ReplayEngine(self.mean, self._settings(new))
            except ValueError as exc:
                result.successful = False
                result.reason = str(exc)
                return result
            engine.continue_from(self.engine)
            engine.output.set_shaping(self.scale, self.offset)
            self.engine = engine
        return result

    def _p(self, name: str):
        return self.get_parameter(name).value

    def _settings(self, override: dict | None = None) -> phase.ReplaySettings:
        o = override or {}

        def g(name):
            return o[name] if name in o else self._p(name)
        return phase.ReplaySettings(
            step_period_s=float(g('step_period_s')), gain=float(g('feedback_gain')),
            min_speed_ratio=float(g('min_speed_ratio')),
            max_speed_ratio=float(g('max_speed_ratio')),
            weights=tuple(float(w) for w in g('weights')),
            footswitch_gain=float(g('footswitch_gain')),
            footswitch_lead_lag=float(g('footswitch_lead_lag')),
            footswitch_period_window=tuple(float(w) for w in g('footswitch_period_window')))

    def _teach_config(self) -> phase.TeachConfig:
        try:
            return phase.TeachConfig(
                samples=int(self._p('reference_samples')),
                min_cycles=int(self._p('teach_min_cycles')),
                min_period_s=float(self._p('teach_min_period_s')),
                max_period_s=float(self._p('teach_max_period_s')),
                max_period_cv=float(self._p('teach_max_period_cv')),
                period_outlier=float(self._p('teach_period_outlier')),
                max_shape_error=float(self._p('teach_max_shape_error')),
                max_outlier_fraction=float(self._p('teach_max_outlier_fraction')),
                min_lateral_amplitude_m=float(self._p('teach_min_lateral_amplitude_m')))
        except ValueError as exc:
            raise ValueError(f'{self.get_name()}: teach parameters: {exc}') from exc

    def _max_offset(self) -> np.ndarray:
        m, r = float(self._p('max_offset_m')), float(self._p('max_offset_rad'))
        return np.array([m if u == 'm' else r for u in TASK_AXIS_UNITS])

    # ------------------------------------------------------------------ reference bookkeeping
    def _install(self, mean: phase.MeanTrajectory, engine: phase.ReplayEngine | None = None) -> None:
        """Make ``mean`` the reference; the next replay step starts in phase with the estimate."""
        engine = engine or phase.ReplayEngine(mean, self._settings())
        engine.output.set_shaping(self.scale, self.offset)
        self.mean = mean
        self.engine = engine
        self._publish_mean()

    # ------------------------------------------------------------------ hot path
    def _on_footswitches(self, msg: Footswitches) -> None:
        # Queued and consumed with the KinematicState of the same step, so the order of the two
        # streams' arrival does not change the result.
        self._fs_queue.append((int(msg.step), msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                               bool(msg.right)))

    def _consume_footswitches(self, step: int) -> None:
        # Footswitch samples already delivered but not yet dispatched are taken here: one
        # executor callback per plant step instead of two.
        take = self._take_footswitches
        if take is not None:
            while (m := take()) is not None:
                self._on_footswitches(m)
        q = self._fs_queue
        while q and q[0][0] <= step:
            k, t, right = q.popleft()
            if k <= self._fs_last_step:
                continue   # re-published sample (lockstep start-up)
            self._fs_last_step = k
            rising = right and not self._fs_right
            self._fs_right = right
            if rising and self.recording is not None:
                self.teach_buffer.add_heel_strike(t)
            if self.engine is not None:
                self.engine.footswitch_sample(t, right)

    def _on_state(self, msg: KinematicState) -> None:
        k = int(msg.step)
        stamp = msg.header.stamp
        t = stamp.sec + 1e-9 * stamp.nanosec
        if k == self._last_step:
            # The plant re-publishes sample k until the graph is up: answer it again, unchanged.
            self.pub_reference.publish(self._ref_msg)
            return
        gap = k - self._last_step - 1 if self._last_step >= 0 and k > self._last_step else 0
        if k < self._last_step:
            self._fs_last_step = -1   # the plant restarted
            if self.engine is not None:
                self.engine.realign()
        self._last_step = k
        self._consume_footswitches(k)
        pos = msg.position
        vel = msg.velocity
        valid = bool(msg.valid)
        if self.recording is not None and valid:
            if not self.teach_buffer.append(t, pos, vel) and self.teach_buffer.overflowed:
                self.get_logger().warning('teach buffer full: later samples are not recorded',
                                          throttle_duration_sec=10.0)
        replaying = self.mode == 'replay'
        ref = self._ref_msg
        eng = self.engine
        ph = self._phase_msg
        ph.header.stamp = stamp
        ph.step = k
        ph.estimator = _ESTIMATOR_CODE[self.estimator]
        ph.sync = self.sync
        ph.replaying = replaying
        if eng is not None:
            if gap and replaying:
                eng.catch_up(gap)
            eng.step(t, pos, vel, valid=valid, replaying=replaying, sync=self.sync,
                     estimator=self.estimator)
            ph.t_est = eng.t_est if self.estimator == 'state' or eng.footswitch is None \
                else self._fs_phase(t)
            ph.t_rep = eng.t_rep
            ph.error = eng.error
            ph.speed = eng.speed
            ph.nominal_speed = eng.timer.nominal_speed
            ph.match_distance = eng.distance
        else:
            ph.t_est = ph.t_rep = ph.error = ph.speed = ph.nominal_speed = 0.0
            ph.match_distance = 0.0
        # Reference for step k + 1.
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec + self._step_ns
        ref.header.stamp.sec = ns // 1_000_000_000
        ref.header.stamp.nanosec = ns % 1_000_000_000
        ref.step = k + 1
        if replaying and eng is not None:
            ref.replay_time = eng.reference(ref.position, ref.velocity)
            ref.pam_active = True
            ref.pogo_active = self.pogo
            if not self.pogo:
                ref.position[POGO_AXES] = pos[POGO_AXES]
                ref.velocity[POGO_AXES] = 0.0
        else:
            # Not under position control: hold the measured pose (no PD force if ever used).
            ref.position[:] = pos
            ref.velocity[:] = 0.0
            ref.replay_time = 0.0
            ref.pam_active = False
            ref.pogo_active = False
        self.pub_reference.publish(ref)
        self.pub_phase.publish(ph)

    def _fs_phase(self, t: float) -> float:
        p = self.engine.footswitch.phase(t)
        return p if math.isfinite(p) else 0.0

    # ------------------------------------------------------------------ safety
    def _on_safety(self, msg: SafetyStatus) -> None:
        state = int(msg.state)
        previous = self._safety_state
        self._safety_state = state
        if state == SafetyStatus.STATE_VENTED:
            if self.mode != 'vented' or previous is None:
                dropped = ' (teach recording discarded)' if self.recording else ''
                self._stop_recording()
                self.mode = 'vented'
                why = msg.fault_name or msg.message or 'vented'
                self.message = f'safety vented: {why}{dropped}'
                self.get_logger().warning(self.message)
                self._publish_mode()
        elif state == SafetyStatus.STATE_ARMED and self.mode == 'vented':
            self.mode = 'backdrive'
            self.message = 'safety armed: backdrive'
            self.get_logger().info(self.message)
            self._publish_mode()

    # ------------------------------------------------------------------ services
    def _on_set_mode(self, req: SetMode.Request, res: SetMode.Response) -> SetMode.Response:
        if self.active:
            ok, message = self._set_mode(req)
        else:
            ok, message = False, f'the replay node is {self.lifecycle_state}, not active'
        res.success = ok
        res.message = message
        res.mode = self.mode
        if ok:
            self.message = message
            self._publish_mode()
            self.get_logger().info(f'set_mode {req.mode}: {message}')
        else:
            self.get_logger().warning(f'set_mode {req.mode!r} refused: {message}')
        return res

    def _set_mode(self, req: SetMode.Request) -> tuple[bool, str]:
        """Validate everything first; change state only when the whole request is acceptable."""
        mode = req.mode.strip().lower()
        if mode not in REQUESTS:
            return False, f'unknown mode {req.mode!r}; one of {", ".join(REQUESTS)}'
        if self.mode == 'vented':
            return False, f'workcell is vented ({self.message}); reset safety first'
        estimator = req.estimator.strip().lower() or 'state'
        if estimator not in phase.ESTIMATORS:
            return False, f'unknown estimator {req.estimator!r}; one of {", ".join(phase.ESTIMATORS)}'
        scale = np.asarray(req.amplitude_scale, dtype=float)
        offset = np.asarray(req.offset, dtype=float)
        if mode == 'cancel':
            if self.recording is None:
                return False, 'no teach recording to cancel'
            was = self.recording
            self._stop_recording()
            if was == 'teach':
                self.mode = 'backdrive'
                return True, 'teach cancelled, recording discarded: backdrive'
            return True, 'leg teach cancelled, recording discarded: replay continues'
        if req.teach_pogo and (mode != 'replay' or req.pogo):
            return False, ('teach_pogo records the legs while PAM replays: needs mode replay '
                           'with pogo false')
        # A running recording becomes the candidate reference (nothing installed yet).
        mean = self.mean
        note = ''
        if self.recording is not None:
            try:
                mean, report = self._compute_teach()
            except TeachError as exc:
                return False, f'{exc}; recording continues (mode cancel discards it)'
            note = f'new mean trajectory: {report.summary()}; '
        # Scale and offset are replay settings; outside replay they only have to be sane.
        if mode in ('teach', 'backdrive'):
            reason = phase.shaping_problem(
                None, scale, offset, max_scale=float(self._p('max_amplitude_scale')),
                max_offset=self._max_offset(), pogo=False)
            if reason:
                return False, reason
        if mode == 'teach':
            self._commit(mean, mode='teach', sync=req.sync, estimator=estimator,
                         pogo=bool(req.pogo), scale=scale, offset=offset)
            self._start_recording('teach', bool(req.pogo))
            what = 'PAM + POGO' if req.pogo else 'PAM'
            return True, f'{note}teach: recording {what} in backdrive'
        if mode == 'backdrive':
            self._commit(mean, mode='backdrive', sync=req.sync, estimator=estimator,
                         pogo=bool(req.pogo), scale=scale, offset=offset)
            return True, f'{note}backdrive'
        # replay
        if mean is None:
            return False, 'no reference: teach one (mode teach) or load one first'
        if req.pogo and not mean.has_pogo:
            return False, ('the reference has no taught POGO axes: teach the legs first '
                           '(replay with teach_pogo) or replay PAM only')
        if estimator == 'footswitch' and not math.isfinite(mean.heel_strike_phase):
            return False, ('the footswitch estimator needs the reference\'s heel-strike phase, '
                           'unknown for this reference (taught without footswitches, or planned)')
        reason = self._check_shaping(mean, scale, offset, bool(req.pogo))
        if reason:
            return False, reason
        self._commit(mean, mode='replay', sync=req.sync, estimator=estimator,
                     pogo=bool(req.pogo), scale=scale, offset=offset)
        if req.teach_pogo:
            self._start_recording('legs', True)
        parts = [f'sync {"on" if self.sync else "off"}', f'estimator {self.estimator}',
                 'PAM + POGO' if self.pogo else 'PAM only']
        if req.teach_pogo:
            parts.append('recording the legs (next set_mode computes the PAM + POGO reference)')
        return True, f'{note}replay: ' + ', '.join(parts)

    def _check_shaping(self, mean, scale, offset, pogo: bool) -> str | None:
        return phase.shaping_problem(
            mean, scale, offset, max_scale=float(self._p('max_amplitude_scale')),
            max_offset=self._max_offset(), pogo=pogo,
            geometry=self.geometry if self._p('check_workspace') else None)

    def _compute_teach(self) -> tuple[phase.MeanTrajectory, object]:
        buf = self.teach_buffer
        if len(buf) < 2:
            raise TeachError('teach too short: nothing recorded yet')
        mean, report = phase.compute_mean_trajectory(
            buf.t, buf.position, buf.velocity, heel_strikes=buf.heel_strikes,
            has_pogo=self.record_pogo, config=self._teach_config(), source='teach')
        if not self.record_pogo and self.mean is not None and self.mean.has_pogo:
            mean = mean.with_pogo_from(self.mean)
        return mean, report

    def _commit(self, mean, *, mode: str, sync: bool, estimator: str, pogo: bool,
                scale: np.ndarray, offset: np.ndarray) -> None:
        was_replaying = self.mode == 'replay'
        self._stop_recording()
        self.sync = bool(sync)
        self.estimator = estimator
        self.pogo = pogo
        self.scale = scale.copy()
        self.offset = offset.copy()
        if mean is not self.mean:
            self._install(mean)
            if self.engine is not None:
                self.engine.realign()
        elif self.engine is not None:
            self.engine.output.set_shaping(self.scale, self.offset)
            if not was_replaying:
                self.engine.realign()
        self.mode = mode

    def _start_recording(self, kind: str, pogo: bool) -> None:
        self.teach_buffer.clear()
        self.recording = kind
        self.record_pogo = pogo

    def _stop_recording(self) -> None:
        self.recording = None
        self.teach_buffer.clear()

    def _on_save(self, req: FilePath.Request, res: FilePath.Response) -> FilePath.Response:
        if self.mean is None:
            res.success, res.message = False, 'no reference to save'
            return res
        try:
            path = self.mean.save(req.path)
        except phase.MeanTrajectoryError as exc:
            res.success, res.message = False, str(exc)
            return res
        res.success, res.message = True, f'saved to {path}'
        return res

    def _on_load(self, req: FilePath.Request, res: FilePath.Response) -> FilePath.Response:
        if self.mode == 'replay' or self.recording is not None:
            res.success = False
            res.message = f'cannot change the reference in mode {self.mode}; switch to backdrive first'
            return res
        try:
            mean = phase.MeanTrajectory.load(req.path)
            engine = phase.ReplayEngine(mean, self._settings())
        except (phase.MeanTrajectoryError, ValueError) as exc:
            res.success, res.message = False, str(exc)
            return res
        self._install(mean, engine)
        self.message = (f'reference loaded from {mean.source}: T0 = {mean.period_s:.3f} s, '
                        f'{mean.samples} samples, {"PAM + POGO" if mean.has_pogo else "PAM"}')
        self._publish_mode()
        res.success, res.message = True, self.message
        return res

    # ------------------------------------------------------------------ latched outputs
    def _publish_mode(self, final: bool = False) -> None:
        if not (self.active or final):
            return
        m = ModeState()
        m.header.stamp = self.get_clock().now().to_msg()
        m.mode = self.mode
        m.sync = self.sync
        m.estimator = self.estimator
        m.pogo = self.pogo
        m.amplitude_scale = self.scale.astype(float)
        m.offset = self.offset.astype(float)
        m.reference_available = self.mean is not None
        m.reference_has_pogo = bool(self.mean is not None and self.mean.has_pogo)
        m.reference_period_s = float(self.mean.period_s) if self.mean is not None else 0.0
        m.message = self.message
        self.pub_mode.publish(m)

    def _publish_mean(self) -> None:
        mean = self.mean
        if not self.active:
            return
        m = MeanTrajectory()
        m.header.stamp = self.get_clock().now().to_msg()
        m.period_s = float(mean.period_s)
        m.samples = int(mean.samples)
        m.cycles = int(mean.cycles)
        m.has_pogo = bool(mean.has_pogo)
        m.position = mean.position.ravel().tolist()
        m.velocity = mean.velocity.ravel().tolist()
        m.source = mean.source
        self.pub_mean.publish(m)


def mean_from_message(msg: MeanTrajectory) -> phase.MeanTrajectory:
    """Turn a received MeanTrajectory message back into the core type (for tools and tests)."""
    n = int(msg.samples)
    return phase.MeanTrajectory(np.asarray(msg.position).reshape(n, N_TASK),
                                np.asarray(msg.velocity).reshape(n, N_TASK), msg.period_s,
                                cycles=msg.cycles, has_pogo=msg.has_pogo, source=msg.source)


def main() -> int:
    # The EventsExecutor of this rclpy (7.1.5) spins at ~30% CPU while idle and ignores SIGINT;
    # the single-threaded executor is cheap enough at 500 Hz for this node.
    return run_node(ReplayNode, events_executor=False)


if __name__ == '__main__':
    raise SystemExit(main())
