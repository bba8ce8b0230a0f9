"""Evidence of phase synchronization (issue 4), in lockstep on simulated subjects.

The CI scenario (:func:`run_scenario`: teach, sync off and on, cadence steps, footswitch
glitches) runs on :class:`InProcessSync`: the in-process runner (pam_pogo_control/inprocess.py),
the nodes' logic with graph.yaml's parameters and the real safety monitors, in one loop without
DDS (the lockstep graph's samples bit for bit: test_protocol_determinism.py). :class:`SyncGraph`
drives the graph itself, with the same interface: plant, kinematics, controller and replay as
their own processes (pam_pogo_common.launcher), the test client playing the safety node
(SafetyStatus ARMED, latched; a Heartbeat for every CylinderStates; /plant/reset_vent) unless
PAM_POGO_TEST_REAL_SAFETY=1 brings up the real one. It runs the longer per-subject benchmark and
the scenario at length (:func:`run_benchmarks`, bench/bench_replay.py) and, with the real safety
node, the safety soak (test_safety_faults.py, ``run_soak``). Ground truth (/sim/ground_truth)
is only read here, to evaluate:

* robot-walker phase lag: ``wrap(true walker phase - T_rep)``, sampled once per walker cycle
  (at the walker's own lateral minimum, where its phase wraps);
* estimator error: ``wrap(T_est - true walker phase)`` on every replaying sample: bias (mean) and
  SD separately;
* lateral amplitude: half the peak-to-peak true lateral position in each walker cycle.
"""
from __future__ import annotations

import importlib.util
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pam_pogo_core import phase
from pam_pogo_core.analysis.signals import circular_sd, robot_walker_lag, walker_cycle_starts
from pam_pogo_core.topics import GAIT_PHASE, GROUND_TRUTH
from pam_pogo_core.timing import SAMPLE_PERIOD_S

MODULES = {
    'plant': 'pam_pogo_sim.plant_node',
    'kinematics': 'pam_pogo_control.kinematics_node',
    'controller': 'pam_pogo_control.controller_node',
    'replay': 'pam_pogo_control.replay_node',
}
STEP_S = SAMPLE_PERIOD_S
WALL_TIMEOUT_S = 120.0
# Replay uses the real safety node when asked to (and it is built); else the stand-in.
REAL_SAFETY = os.environ.get('PAM_POGO_TEST_REAL_SAFETY', '') == '1'


def missing_nodes() -> list[str]:
    """Nodes of the graph whose module is not there yet."""
    return [name for name, mod in MODULES.items() if importlib.util.find_spec(mod) is None]


def free_domain(tries: int = 20, listen_s: float = 1.5) -> int:
    """A ROS domain with no other participant on this host (the suite's allocation first).

    A whole graph uses fixed topic names, so another test's nodes on the same domain would mix
    in (a stray safety node's VENTED status, a second plant's samples); a domain where nothing
    is discovered within ``listen_s`` is taken instead.
    """
    from conftest import _next_domain
    from rostest_helpers import TestClient
    for _ in range(tries):
        d = _next_domain()
        with TestClient(f'domain_probe_{os.getpid()}', domain_id=d) as probe:
            time.sleep(listen_s)
            others = [n for n, _ns in probe.node.get_node_names_and_namespaces()
                      if n != probe.node.get_name()]
        if not others:
            return d
    raise RuntimeError(f'no free ROS domain found in {tries} tries')


def _taker(sub: Any):
    """Take the next queued message of ``sub`` (None when empty), as rclpy's executor does."""
    take = sub.handle.take_message

    def take_next():
        try:
            with sub.handle:
                got = take(sub.msg_type, False)
        except Exception:  # noqa: BLE001 - InvalidHandle while shutting down: nothing to take
            return None
        return None if got is None else got[0]
    return take_next


# ------------------------------------------------------------------ evaluation (pure numpy)
def amplitude_per_cycle(gt_phase: np.ndarray, y: np.ndarray) -> np.ndarray:
    idx = walker_cycle_starts(gt_phase)
    return np.array([0.5 * np.ptp(y[a:b]) for a, b in zip(idx[:-1], idx[1:])])


@dataclass
class Window:
    """Per-step recordings over a stretch of sim time (arrays aligned on plant steps)."""

    t: np.ndarray
    gt_phase: np.ndarray
    gt_y: np.ndarray
    gt_cadence: np.ndarray
    t_est: np.ndarray
    t_rep: np.ndarray
    speed: np.ndarray
    replaying: np.ndarray

    def lags(self) -> np.ndarray:
        return robot_walker_lag(self.gt_phase, self.t_rep)

    def estimator_error(self) -> np.ndarray:
        r = self.replaying
        return phase.wrap_phase(self.t_est[r] - self.gt_phase[r])

    def amplitudes(self) -> np.ndarray:
        return amplitude_per_cycle(self.gt_phase, self.gt_y)

    def mean_period(self) -> float:
        return float(1.0 / np.mean(self.gt_cadence))


# ------------------------------------------------------------------ the graph driver
class SyncGraph:
    """Brings up plant + kinematics + controller + replay in lockstep and plays the safety node."""

    def __init__(self, subject: str, domain_id: int, log_dir: Path, *, seed: int = 1,
                 plant_params: dict[str, Any] | None = None) -> None:
        from pam_pogo_common.launcher import load_graph
        nodes = list(MODULES) + (['safety'] if REAL_SAFETY else [])
        # Lockstep waits (wall clock) generous enough for this shared, loaded machine: a late
        # command, heartbeat or reference is waited for instead of stepping without it, so a
        # run is the same on a loaded machine as on an idle one.
        params = {'plant': {'subject_file': f'subjects/{subject}.yaml', 'seed': seed,
                            'lockstep_timeout_s': 3.0, **(plant_params or {})},
                  'controller': {'reference_wait_s': 1.0, 'reference_timeout_s': 10.0}}
        self.graph = load_graph('graph.yaml', domain_id=domain_id, only=nodes, params=params,
                                log_dir=log_dir, time_mode='lockstep')
        self.subject = subject
        self.domain_id = domain_id
        self.client = None
        self._takers: list = []
        cap = 400_000
        self._gt = np.full((cap, 4), np.nan)     # phase, y, cadence, filled
        self._gp = np.full((cap, 5), np.nan)     # t_est, t_rep, speed, replaying, filled
        self.last_step = -1
        self.mode = None
        self.safety_state = None

    # -- lifecycle --
    def __enter__(self) -> 'SyncGraph':
        from pam_pogo_msgs.msg import (CylinderStates, GaitPhase, GroundTruth, Heartbeat,
                                       ModeState, SafetyStatus)
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.node import Node
        from rostest_helpers import TestClient

        from pam_pogo_common import qos
        from pam_pogo_core import topics
        from rostest_helpers import TRANSITIONS
        from rostest_helpers import wait_matched
        self.graph.start()
        try:
            self.client = TestClient('sync_graph_test', domain_id=self.domain_id,
                                     use_sim_time=True)
            n = self.client.node
            quiet = SubscriptionEventCallbacks(use_default_callbacks=False)
            # The two 500 Hz evaluation streams are read from a node the executor never wakes
            # for: taken in the heartbeat callback (one wake-up per plant step, not three).
            self._side = Node('sync_graph_recorder', context=self.client.context)
            subs = [self._side.create_subscription(GroundTruth, topics.GROUND_TRUTH,
                                                   self._on_gt, qos.LOOP, event_callbacks=quiet),
                    self._side.create_subscription(GaitPhase, topics.GAIT_PHASE, self._on_gp,
                                                   qos.LOOP, event_callbacks=quiet)]
            self._takers = [(_taker(subs[0]), self._on_gt), (_taker(subs[1]), self._on_gp)]
            subs.append(n.create_subscription(ModeState, topics.MODE, self._on_mode,
                                              TRANSITIONS))
            n.create_subscription(SafetyStatus, topics.SAFETY_STATUS, self._on_safety,
                                  TRANSITIONS)
            if not REAL_SAFETY:
                self._hb = Heartbeat()
                self._hb.node = '/safety'
                self.pub_hb = n.create_publisher(Heartbeat, topics.SAFETY_HEARTBEAT, qos.LOOP)
                self.pub_safety = n.create_publisher(SafetyStatus, topics.SAFETY_STATUS,
                                                     qos.LATCHED)
                self._publish_safety(SafetyStatus.STATE_VENTED, 'vented by the test stand-in')
                subs += [self.pub_hb, self.pub_safety,
                         n.create_subscription(CylinderStates, topics.CYLINDER_STATES,
                                               self._on_cyl, qos.LOOP, event_callbacks=quiet)]
            else:
                self.client.node.create_timer(0.005, self._drain)
            # Matched to the nodes' endpoints before the loop closes: every sample is seen.
            self.graph.configure()
            wait_matched(self.client, subs)
            self.graph.activate()
            self.graph.wait_ready()
            self.client.wait_for(lambda: self.last_step > 0 or self._dead(), WALL_TIMEOUT_S,
                                 'the plant stepping')
            self._check_alive()
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            self._takers = []
            time.sleep(0.1)            # a drain in progress on the spin thread ends
            self._side.destroy_node()
            self.client.close()
            self.client = None
        self.graph.stop()

    def _dead(self) -> bool:
        return any(not self.graph.alive(nm) for nm in self.graph.nodes)

    def _check_alive(self) -> None:
        for name in self.graph.nodes:
            if not self.graph.alive(name):
                raise RuntimeError(f'node {name} died:\n{self.graph.log_tail(name, 30)}')

    # -- callbacks (keep them cheap: 500 Hz each) --
    def _on_gt(self, m) -> None:
        k = m.step
        if k < self._gt.shape[0]:
            self._gt[k] = (m.gait_phase, m.position[1], m.cadence_hz, 1.0)
        if k > self.last_step:
            self.last_step = k

    def _on_gp(self, m) -> None:
        k = m.step
        if k < self._gp.shape[0]:
            self._gp[k] = (m.t_est, m.t_rep, m.speed, float(m.replaying), 1.0)

    def _on_cyl(self, m) -> None:
        hb = self._hb
        hb.header.stamp = m.header.stamp
        hb.step = m.step
        self.pub_hb.publish(hb)
        self._drain()

    def _drain(self) -> None:
        for take, handle in self._takers:
            while (m := take()) is not None:
                handle(m)

    def _on_mode(self, m) -> None:
        self.mode = m

    def _on_safety(self, m) -> None:
        self.safety_state = m.state

    # -- commands --
    @property
    def now_s(self) -> float:
        return self.last_step * STEP_S

    def _publish_safety(self, state: int, message: str) -> None:
        from pam_pogo_msgs.msg import SafetyStatus
        s = SafetyStatus()
        s.state = state
        s.message = message
        s.header.stamp = self.client.node.get_clock().now().to_msg()
        self.pub_safety.publish(s)

    def arm(self) -> None:
        from pam_pogo_msgs.msg import SafetyStatus
        from std_srvs.srv import Trigger
        if REAL_SAFETY:
            name = '/safety/reset'
        else:
            self._publish_safety(SafetyStatus.STATE_ARMED, 'armed by the test stand-in')
            name = '/plant/reset_vent'
        deadline = time.monotonic() + WALL_TIMEOUT_S
        while True:
            res = self.client.call(Trigger, name, Trigger.Request(), timeout=WALL_TIMEOUT_S)
            if res.success:
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f'{name} refused: {res.message}')
            time.sleep(0.5)
        self.client.wait_for(lambda: self.mode is not None and self.mode.mode == 'backdrive',
                             WALL_TIMEOUT_S, 'mode backdrive')

    def set_plant(self, **params: Any) -> None:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        req = SetParameters.Request()
        for name, value in params.items():
            pv = ParameterValue()
            if isinstance(value, bool):
                pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
            else:
                pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
            req.parameters.append(Parameter(name=name.replace('__', '.'), value=pv))
        res = self.client.call(SetParameters, '/plant/set_parameters', req,
                               timeout=WALL_TIMEOUT_S)
        bad = [f'{p.name}: {r.reason}' for p, r in zip(req.parameters, res.results)
               if not r.successful]
        if bad:
            raise RuntimeError(f'plant refused parameters: {bad}')

    def set_mode(self, mode: str, **kw: Any) -> str:
        from pam_pogo_msgs.srv import SetMode
        req = SetMode.Request()
        req.mode = mode
        for k, v in kw.items():
            setattr(req, k, v)
        res = self.client.call(SetMode, '/replay/set_mode', req, timeout=WALL_TIMEOUT_S)
        if not res.success:
            raise RuntimeError(f'set_mode {mode} {kw} refused: {res.message}')
        return res.message

    def run(self, seconds: float) -> Window:
        """Let ``seconds`` of sim time pass; return the recordings of that stretch."""
        start = self.last_step + 1
        end = start + int(round(seconds / STEP_S))
        deadline = time.monotonic() + WALL_TIMEOUT_S + 20.0 * seconds
        while self.last_step < end:
            if time.monotonic() > deadline:
                raise TimeoutError(f'sim time stalled at {self.now_s:.2f} s')
            if self._dead():
                self._check_alive()
            if self.safety_state == 0 and self.mode is not None and self.mode.mode == 'vented':
                raise RuntimeError(f'the graph vented: {self.mode.message}')
            time.sleep(0.05)
        self.client.wait_for(lambda: np.all(self._gp[end - 5:end, 4] == 1.0), WALL_TIMEOUT_S,
                             'the replay node\'s answers for the last steps')
        gt = self._gt[start:end]
        gp = self._gp[start:end]
        ok = (gt[:, 3] == 1.0) & (gp[:, 4] == 1.0)
        steps = np.arange(start, end)[ok]
        return Window(t=steps * STEP_S, gt_phase=gt[ok, 0], gt_y=gt[ok, 1],
                      gt_cadence=gt[ok, 2], t_est=gp[ok, 0], t_rep=gp[ok, 1],
                      speed=gp[ok, 2], replaying=gp[ok, 3] == 1.0)

    def teach(self, seconds: float, *, assist: float = 0.6) -> str:
        """Backdrive teach of PAM with the trainers assisting; return the teach summary."""
        self.set_plant(robot_attached=True, walker__trainer_assist=assist)
        self.set_mode('teach', pogo=False)
        self.run(seconds)
        return self.set_mode('backdrive')


class InProcessSync:
    """:class:`SyncGraph`'s interface on the in-process runner (pam_pogo_control/inprocess.py):
    the nodes' logic with graph.yaml's parameters, in one loop without DDS, as the lockstep
    graph runs it (bit for bit: test_protocol_determinism.py), at ~10x the graph's speed here.
    The safety node is the real one's logic (SyncGraph plays a stand-in that only arms and
    heartbeats), so a fault raises instead of passing unnoticed."""

    def __init__(self, subject: str, *, seed: int = 1,
                 plant_params: dict[str, Any] | None = None) -> None:
        from pam_pogo_common.launcher import load_graph
        from pam_pogo_control.inprocess import InProcessWorkcell, node_parameters
        params = {'plant': {'subject_file': f'subjects/{subject}.yaml', 'seed': seed,
                            **(plant_params or {})}}
        graph = load_graph('graph.yaml', domain_id=0, params=params, time_mode='lockstep')
        self.subject = subject
        self._gt = np.full((400_000, 4), np.nan)     # as SyncGraph's (its _on_gt, _on_gp)
        self._gp = np.full((400_000, 5), np.nan)
        self.last_step = -1
        self.cell = InProcessWorkcell(node_parameters(graph, keep_hold=False), self)
        self.cell.advance_to(1)                      # the graph's first held step

    def __enter__(self) -> 'InProcessSync':
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    _on_gt = SyncGraph._on_gt
    _on_gp = SyncGraph._on_gp

    def record(self, topic: str, msg: Any, log_ns: int) -> None:
        """The workcell's recorder: the two evaluation streams by step, as SyncGraph's
        subscriptions record them."""
        if topic == GROUND_TRUTH:
            self._on_gt(msg)
        elif topic == GAIT_PHASE:
            self._on_gp(msg)

    @property
    def now_s(self) -> float:
        return self.cell.step * STEP_S

    def arm(self) -> None:
        ok, message = self.cell.reset()
        if not ok:
            raise RuntimeError(f'/safety/reset refused: {message}')
        assert self.cell.replay.mode == 'backdrive', self.cell.replay.mode

    def set_plant(self, **params: Any) -> None:
        self.cell.set_plant({name.replace('__', '.'): value for name, value in params.items()})

    def set_mode(self, mode: str, **kw: Any) -> str:
        from pam_pogo_core.replay import ModeRequest
        ok, message = self.cell.set_mode(ModeRequest(mode=mode, **kw))
        if not ok:
            raise RuntimeError(f'set_mode {mode} {kw} refused: {message}')
        return message

    def run(self, seconds: float) -> Window:
        start = self.cell.step + 1
        end = start + int(round(seconds / STEP_S))
        self.cell.advance_to(end - 1)                # samples start..end-1 answered
        if self.cell.tripped is not None:
            f = self.cell.tripped
            raise RuntimeError(f'safety vented at {self.now_s:.2f} s: {f.name} ({f.message})')
        gt, gp = self._gt[start:end], self._gp[start:end]
        assert np.all(gt[:, 3] == 1.0) and np.all(gp[:, 4] == 1.0)   # every step, in process
        steps = np.arange(start, end)
        return Window(t=steps * STEP_S, gt_phase=gt[:, 0], gt_y=gt[:, 1], gt_cadence=gt[:, 2],
                      t_est=gp[:, 0], t_rep=gp[:, 1], speed=gp[:, 2],
                      replaying=gp[:, 3] == 1.0)

    teach = SyncGraph.teach


def ideal_timer(w: Window, start: int, nominal_speed: float, gain: float) -> np.ndarray:
    """The P-law timer u = f0 + K e driven by the walker's *true* phase, from sample ``start``.

    It starts at the steady lag of the walker's cadence there, (f - f0) / K: where a perfect
    estimator would have the timer once the step's own transient is over. Afterwards it follows
    the walker's true phase, so it also carries the lag the P-law adds while the walker's
    cadence is still settling (a ramp of rate a adds a / K^2).
    """
    phi = w.gt_phase[start:]
    dt = np.diff(w.t[start:])
    out = np.empty_like(phi)
    out[0] = phi[0] - (w.gt_cadence[start] - nominal_speed) / gain
    for k in range(dt.size):   # a recursion through wrap(): evaluation only, not a hot path
        out[k + 1] = out[k] + dt[k] * (nominal_speed + gain * phase.wrap_phase(phi[k] - out[k]))
    return out


def relock_time(w: Window, step_at_s: float, nominal_speed: float, *, gain: float = 2.5,
                tol: float = 0.02) -> float:
    """Time from ``step_at_s`` until the replay timer is locked to the walker again.

    "Locked" is measured against the timer an ideal P-law would run on the walker's true phase
    (:func:`ideal_timer`): with u = f0 + K e the locked timer lags a walker of cadence f by
    (f - f0) / K, and after a cadence step the walker's own cadence keeps settling for seconds
    (its perturbation-driven speed-up decays), which the ideal timer follows with the P-law's
    own lag. The replay timer minus the ideal one must stay within ``tol`` of its circular mean
    over the second half of the window (which holds the estimator's bias) for the rest of the
    window. NaN if never.
    """
    start = int(np.searchsorted(w.t, step_at_s))
    dev = phase.wrap_phase(ideal_timer(w, start, nominal_speed, gain) - w.t_rep[start:])
    tail = dev[dev.size // 2:]
    ang = 2 * np.pi * tail
    ref = math.atan2(np.sin(ang).mean(), np.cos(ang).mean()) / (2 * np.pi)
    off = np.abs(phase.wrap_phase(dev - ref))
    bad = np.flatnonzero(off > tol)
    if bad.size == 0:
        return 0.0
    if bad[-1] >= dev.size - 1:
        return float('nan')
    return float(w.t[start + bad[-1] + 1] - step_at_s)


# ------------------------------------------------------------------ the CI scenario
CI_SUBJECT = 'UNI1'
CI_CADENCE_SCALE = 1.08   # walker 8% faster than taught (beyond what UNI1's entrainment can pull)
GLITCH_RATE_HZ = 1.0


def run_scenario(g: SyncGraph, *, teach_s: float = 9.0, off_s: float = 12.0,
                 on_s: float = 8.0, step_s: float = 4.0, fs_s: float = 5.0,
                 glitch_s: float = 15.0,
                 cadence_scale: float = CI_CADENCE_SCALE) -> dict[str, Any]:
    """One session: teach, sync off, sync on, cadence steps +-15%, footswitch glitches.

    Glitches are a Poisson process over both switches, and the footswitch baseline reads the
    right heel only: ``glitch_s`` at GLITCH_RATE_HZ must hold several of them (15 s at 1 Hz:
    about 7 on the right heel, none at all with probability 0.06 %; 5 s left none in 8 %).

    After the teach the walker's cadence is set ``cadence_scale`` off the taught one; out of
    sync it also reacts to the robot with quicker steps (walker model, paper sections I, V).
    """
    r: dict[str, Any] = {}
    g.arm()
    g.set_plant(footswitch_glitch_rate_hz=0.0)
    r['teach'] = g.teach(teach_s)
    r['T0'] = g_period(r['teach'])
    g.set_plant(walker__trainer_assist=0.0, walker__cadence_scale=cadence_scale)
    g.set_mode('replay', sync=False)
    g.run(1.0)
    r['off'] = g.run(off_s)
    g.set_mode('replay', sync=True)
    g.run(3.0)
    r['on'] = g.run(on_s)
    g.set_plant(walker__cadence_scale=cadence_scale * 1.15)
    r['step_up'] = g.run(step_s)
    g.set_plant(walker__cadence_scale=cadence_scale)
    g.run(3.0)
    g.set_plant(walker__cadence_scale=cadence_scale * 0.85)
    r['step_down'] = g.run(step_s)
    g.set_plant(walker__cadence_scale=cadence_scale)
    g.set_mode('replay', sync=True, estimator='footswitch')
    g.run(2.0)
    r['fs_clean'] = g.run(fs_s)
    g.set_plant(footswitch_glitch_rate_hz=GLITCH_RATE_HZ)
    g.run(1.0)
    r['fs_glitch'] = g.run(glitch_s)
    g.set_mode('replay', sync=True, estimator='state')
    g.run(1.0)
    r['state_glitch'] = g.run(fs_s)
    return r


def g_period(summary: str) -> float:
    """T0 from the replay node's teach summary ('... T0 = 1.234 s ...')."""
    return float(summary.split('T0 = ')[1].split(' s')[0])


@pytest.fixture(scope='module')
def session():
    """The CI scenario in process (:class:`InProcessSync`): the nodes' own logic, 73 s of sim
    time in seconds instead of ten minutes over DDS; bench/bench_replay.py runs it through the
    graph."""
    with InProcessSync(CI_SUBJECT) as g:
        yield run_scenario(g)


@pytest.mark.slow
def test_sync_off_drifts_and_beats(session):
    off, t0 = session['off'], session['T0']
    lag = np.unwrap(off.lags(), period=1.0)
    amp = off.amplitudes()
    cadence_diff = np.mean(off.gt_cadence) - 1.0 / t0
    drift_hz = (lag[-1] - lag[0]) / (off.t[-1] - off.t[0])
    depth = (amp.max() - amp.min()) / amp.mean()
    print(f'sync off: walker {100 * cadence_diff * t0:+.1f}% off the taught cadence, lag drift '
          f'{np.ptp(lag):.2f} cycle in {off.t[-1] - off.t[0]:.0f} s ({drift_hz:.3f} Hz vs cadence '
          f'difference {cadence_diff:.3f} Hz), lateral amplitude {1000 * amp.min():.1f}..'
          f'{1000 * amp.max():.1f} mm')
    assert cadence_diff * t0 > 0.05                   # 8% set, plus its reaction: quicker steps
    assert np.ptp(lag) > 0.5                          # more than half a cycle of drift
    assert drift_hz == pytest.approx(cadence_diff, rel=0.3)   # beats at the cadence difference
    assert depth > 0.25                               # the lateral amplitude waxes and wanes


@pytest.mark.slow
def test_sync_on_holds_the_phase_lag(session):
    on, t0 = session['on'], session['T0']
    lag_sd = circular_sd(on.lags())
    amp = on.amplitudes()
    print(f'sync on: walker {100 * (np.mean(on.gt_cadence) * t0 - 1):+.1f}% off the taught '
          f'cadence, lag SD {100 * lag_sd:.2f}% of the period, amplitude {1000 * amp.min():.1f}..'
          f'{1000 * amp.max():.1f} mm')
    assert lag_sd < 0.05
    assert (amp.max() - amp.min()) / amp.mean() < 0.5 * (
        np.ptp(session['off'].amplitudes()) / session['off'].amplitudes().mean())


@pytest.mark.slow
def test_state_estimator_accuracy_on_one_subject(session):
    err = session['on'].estimator_error()
    print(f'{CI_SUBJECT}: estimator bias {100 * err.mean():+.2f}% SD {100 * err.std():.2f}% '
          f'of the cycle ({err.size} samples)')
    assert err.size > 0.9 * session['on'].t.size
    assert err.std() < 0.03
    assert abs(err.mean()) < 0.03


@pytest.mark.slow
def test_cadence_step_relocks_within_two_cycles(session):
    for key, label in (('step_up', '+15%'), ('step_down', '-15%')):
        w = session[key]
        t_lock = relock_time(w, w.t[0], 1.0 / session['T0'])
        period = w.mean_period()
        print(f'cadence step {label}: re-locked after {t_lock:.2f} s ({t_lock / period:.2f} '
              f'cycles of {period:.2f} s)')
        assert t_lock < 2 * period, label


@pytest.mark.slow
def test_footswitch_glitches_hurt_the_baseline_not_the_state_estimator(session):
    sd = {k: session[k].estimator_error().std() for k in
          ('on', 'fs_clean', 'fs_glitch', 'state_glitch')}
    lag = {k: circular_sd(session[k].lags()) for k in sd}
    print('estimator error SD / lag SD [% of cycle]: ' + ', '.join(
        f'{k} {100 * sd[k]:.2f} / {100 * lag[k]:.2f}' for k in sd))
    assert sd['state_glitch'] < sd['on'] + 0.005       # unaffected by the glitches
    assert lag['state_glitch'] < 0.05
    assert sd['fs_glitch'] > 2 * sd['fs_clean']        # the footswitch baseline degrades
    assert sd['fs_glitch'] > 2 * sd['state_glitch']


def run_benchmarks(subjects: list[str] | None = None, quick: bool = False) -> None:
    """bench/bench_replay.py: per-subject estimator accuracy, then the scenario at length.

    Per subject: teach (trainers assisting), then synchronized replay with the walker 5% faster
    than taught, no trainer: estimator bias and SD against the true phase, the robot-walker lag
    SD, and the mean robot lead wrap(T_rep - true phase) that explains the bias.
    """
    import tempfile

    from pam_pogo_core.config import config_dir
    all_subjects = sorted(p.stem for p in (config_dir() / 'subjects').glob('*.yaml'))
    subjects = all_subjects if subjects is None else subjects
    teach_s, walk_s = (12.0, 20.0) if quick else (20.0, 60.0)

    def out(name: str, value: float, unit: str) -> None:
        print(f'{name}: {value:.2f} {unit}', flush=True)

    with tempfile.TemporaryDirectory(prefix='bench_replay_') as tmp:
        for subj in subjects:
            with SyncGraph(subj, free_domain(), Path(tmp) / subj) as g:
                g.arm()
                g.set_plant(footswitch_glitch_rate_hz=0.0)
                g.teach(teach_s)
                g.set_plant(walker__trainer_assist=0.0, walker__cadence_scale=1.05)
                g.set_mode('replay', sync=True)
                g.run(3.0)
                w = g.run(walk_s)
            err = w.estimator_error()
            lead = phase.wrap_phase(w.t_rep - w.gt_phase)
            out(f'phase.error_bias_pct.{subj}', 100 * err.mean(), '%')
            out(f'phase.error_sd_pct.{subj}', 100 * err.std(), '%')
            out(f'sync.lag_sd_pct.{subj}', 100 * circular_sd(w.lags()), '%')
            out(f'sync.robot_lead_pct.{subj}', 100 * lead.mean(), '%')

        subj = CI_SUBJECT
        with SyncGraph(subj, free_domain(), Path(tmp) / 'scenario') as g:
            r = run_scenario(g, teach_s=teach_s, off_s=walk_s, on_s=walk_s / 2,
                             step_s=8.0, fs_s=walk_s / 3, glitch_s=max(15.0, walk_s / 3))
    t0 = r['T0']
    off, on = r['off'], r['on']
    lag = np.unwrap(off.lags(), period=1.0)
    amp_off, amp_on = off.amplitudes(), on.amplitudes()
    out(f'sync_off.cadence_difference_pct.{subj}', 100 * (np.mean(off.gt_cadence) * t0 - 1), '%')
    out(f'sync_off.lag_range_cycles.{subj}', float(np.ptp(lag)), 'cycle')
    out(f'sync_off.lag_drift_hz.{subj}', (lag[-1] - lag[0]) / (off.t[-1] - off.t[0]), 'Hz')
    out(f'sync_off.cadence_difference_hz.{subj}', np.mean(off.gt_cadence) - 1 / t0, 'Hz')
    out(f'sync_off.amplitude_range_pct.{subj}', 100 * np.ptp(amp_off) / amp_off.mean(), '%')
    out(f'sync_off.error_bias_pct.{subj}', 100 * off.estimator_error().mean(), '%')
    out(f'sync_off.error_sd_pct.{subj}', 100 * off.estimator_error().std(), '%')
    out(f'sync_on.cadence_difference_pct.{subj}', 100 * (np.mean(on.gt_cadence) * t0 - 1), '%')
    out(f'sync_on.lag_sd_pct.{subj}', 100 * circular_sd(on.lags()), '%')
    out(f'sync_on.amplitude_range_pct.{subj}', 100 * np.ptp(amp_on) / amp_on.mean(), '%')
    for key, label in (('step_up', 'plus15pct'), ('step_down', 'minus15pct')):
        w = r[key]
        t_lock = relock_time(w, w.t[0], 1.0 / t0)
        out(f'sync.relock_s.{label}.{subj}', t_lock, 's')
        out(f'sync.relock_cycles.{label}.{subj}', t_lock / w.mean_period(), 'cycle')
    for key, label in (('on', 'state.clean'), ('fs_clean', 'footswitch.clean'),
                       ('fs_glitch', f'footswitch.glitch{GLITCH_RATE_HZ:g}hz'),
                       ('state_glitch', f'state.glitch{GLITCH_RATE_HZ:g}hz')):
        out(f'{label}.error_sd_pct.{subj}', 100 * r[key].estimator_error().std(), '%')
        out(f'{label}.lag_sd_pct.{subj}', 100 * circular_sd(r[key].lags()), '%')


@pytest.mark.slow
def test_the_anchored_estimator_holds_the_weakest_walker_that_eq_2_loses():
    """SCI1 (strength 0.1) taught with the trainers, replayed without them (issue 17): the
    robot moves his body, eq. (2) reads the robot and the replay slips against him; anchored at
    his own heel strikes it holds him (lag SD < 5 %, estimator error SD < 3 % of a cycle)."""
    with InProcessSync('SCI1') as g:
        g.arm()
        g.teach(14.0)
        g.set_plant(walker__trainer_assist=0.0)
        g.set_mode('replay', sync=True, estimator='state')
        g.run(2.0)
        state = g.run(20.0)
        g.set_mode('replay', sync=True, estimator='anchored')
        g.run(3.0)
        anchored = g.run(20.0)
    sd = {name: (circular_sd(w.lags()), circular_sd(w.estimator_error()))
          for name, w in (('state', state), ('anchored', anchored))}
    print('SCI1 replay lag SD / estimator error SD: ' + ', '.join(
        f'{k} {100 * a:.1f} % / {100 * b:.1f} %' for k, (a, b) in sd.items()))
    assert sd['state'][0] > 0.08 and sd['state'][1] > 0.08
    assert sd['anchored'][0] < 0.05 and sd['anchored'][1] < 0.03


def test_evaluation_tells_a_locked_timer_from_a_drifting_one():
    """The metrics above on synthetic windows: they can fail, and measure what they claim."""
    f0, f = 1.0, 1.1
    t = np.arange(0, 10, STEP_S)
    walker = (f * t) % 1.0
    steady = (f - f0) / 2.5
    # Locked after 1 s: the lag decays from 0.3 to the P-law's steady lag.
    lag = steady + (0.3 - steady) * np.exp(-t / 0.2)
    w_lock = Window(t, walker, np.zeros_like(t), np.full_like(t, f), walker,
                    (walker - lag) % 1.0, np.zeros_like(t), np.ones_like(t, bool))
    assert 0.5 < relock_time(w_lock, 0.0, f0) < 1.5
    assert circular_sd(w_lock.lags()[3:]) < 0.01
    # Sync off: the lag drifts at f - f0 and never settles.
    w_off = Window(t, walker, np.zeros_like(t), np.full_like(t, f), walker, (f0 * t) % 1.0,
                   np.zeros_like(t), np.ones_like(t, bool))
    assert math.isnan(relock_time(w_off, 0.0, f0)) or relock_time(w_off, 0.0, f0) > 5.0
    assert np.ptp(np.unwrap(w_off.lags(), period=1.0)) > 0.8
    assert circular_sd(w_off.lags()) > 0.2


def test_relock_follows_a_settling_walker_and_still_sees_a_slow_timer():
    """After a step the walker's cadence keeps settling: a timer that tracks it the way the
    P-law does is locked at once, one that converges slowly is not."""
    f0, gain = 1.0, 2.5
    t = np.arange(0, 6, STEP_S)
    # The walker slows from 1.15 to 0.95 Hz between 2 and 3 s (faster than the P-law follows:
    # a ramp of 0.2 Hz/s adds 0.2 / 2.5^2 = 0.032 cycle of lag).
    f = 1.15 - 0.2 * np.clip(t - 2.0, 0.0, 1.0)
    walker_unwrapped = np.concatenate([[0.0], np.cumsum(f[:-1] * STEP_S)])
    walker = walker_unwrapped % 1.0
    base = Window(t, walker, np.zeros_like(t), f, walker, walker, np.zeros_like(t),
                  np.ones_like(t, bool))
    tracking = ideal_timer(base, 0, f0, gain) + 0.01   # the P-law on a biased estimate
    w_track = Window(t, walker, np.zeros_like(t), f, walker, tracking % 1.0,
                     np.zeros_like(t), np.ones_like(t, bool))
    assert relock_time(w_track, 0.0, f0) < 0.05
    # The same, converging from 0.06 cycle off with a 1.5 s time constant: not locked for
    # ln(0.06 / 0.02) * 1.5 = 1.6 s, nowhere near "at once".
    slow = tracking - 0.06 * np.exp(-t / 1.5)
    w_slow = Window(t, walker, np.zeros_like(t), f, walker, slow % 1.0,
                    np.zeros_like(t), np.ones_like(t, bool))
    assert 1.2 < relock_time(w_slow, 0.0, f0) < 2.0
