"""Benchmark of kinematics and control (issue 3).

Prints one line per figure, ``name: value unit``:

* ``kinematics.solve_median_us`` / ``kinematics.solve_p99_us``: one full solve (trilateration
  of both tripods, Gauss-Newton over the six PAM lengths with Pinocchio Jacobians, POGO, the
  10 x 9 Jacobian) on noisy readings over the workspace, in thread CPU time (the cost of the
  solve; on a shared 2-core machine wall time also counts other processes' time slices, shown
  as ``kinematics.solve_p99_wall_us``). Target: median well under 200 us.
* ``kinematics.estimator_median_us``: the same plus input checks, velocity filters and forces
  (what the node runs per sample).
* ``controller.step_median_us``: one controller step (PD, distribution, force tracking) in
  position mode.
* ``control.force_bandwidth_hz``: -3 dB frequency of net cylinder force / desired force, a PAM
  cylinder held at mid-stroke (pelvis held), the plant's chamber model and pressure sensors,
  50 N sine about 20 N; ``control.force_bandwidth_100n_hz`` the same at 100 N, and
  ``control.force_gain_db_at_<f>hz`` / ``control.force_phase_deg_at_<f>hz`` along the sweep.
  The paper reports 5-10 Hz on the real valves.
* ``backdrive.<subject>.lateral_ratio`` / ``.rotation_ratio`` / ``.device_work_j`` /
  ``.pressure_work_j``: walker walking with the device in backdrive (16 s), amplitudes relative
  to the unattached walker, the device's true mechanical work (ground truth, seal friction
  included) and the paper's pressure-only estimate (with ``--quick`` only UNI1). As in (B),
  trainers assist the subjects with SCI (both runs), an unimpaired one walks alone.
* ``loop.latency_p50_ms`` / ``loop.latency_p99_ms``: wall time from publishing a CylinderStates
  sample to receiving the ValveCommands that answers it, through the kinematics and controller
  processes, realtime mode at 500 Hz, armed, in backdrive. Target: p99 < 2 ms (one period).
  ``loop.answered_fraction``: share of the samples answered. With ``--hops``, the first hop
  alone (sample -> KinematicState received here): ``loop.kinematics_hop_p50_ms`` / ``_p99_ms``.
  Every process runs at the SCHED_FIFO priority config/graph.yaml gives it in realtime mode
  (this one at the plant's); ``--normal-scheduling`` runs them all under the normal scheduler.
* ``loop.echo_latency_p50_ms`` / ``_p99_ms`` / ``loop.echo_answered_fraction``: the same loop
  through bench/loop_echo.py, stand-ins that answer without computing: the floor that rclpy,
  DDS and this machine set under ``loop.latency_*``.
* ``loop.composed_*``: the same loop with kinematics and controller in one process
  (config/graph_composed.yaml), in the same run.
* ``loop.overhead_ratio_p99`` / ``loop.composed_overhead_ratio_p99``: loop p99 over the echo
  chain's p99 of the same run.
* ``loop.<process>_cpu_per_sample_us`` (``kinematics``, ``controller``, ``composed``, and
  ``echo_kinematics``/``echo_controller``): the process's CPU time (all threads, /proc) per
  sample over the measured run; ``..._main_thread_cpu_per_sample_us`` its main thread alone
  (executor and callbacks; the rest is the middleware's threads).
* ``platform.stalls_over_2ms_per_s`` / ``platform.stall_max_ms`` / ``platform.time_lost_fraction``:
  one process spinning on the clock, nothing else of ours running: how often the machine takes
  the CPU away from a running thread for more than one 500 Hz period (on a virtual machine: the
  host preempting its cores), the longest such gap and the share of time lost to gaps > 0.5 ms.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pam_pogo_core import geometry as g
from pam_pogo_core.control import Controller, ForceTracker, Reference
from pam_pogo_core.kinematics import KinematicsEstimator, PamPogoKinematics
from pam_pogo_core.loop import ControlLoop
from pam_pogo_core.pneumatics import CylinderBank

ROOT = Path(__file__).resolve().parents[1]
DT = 0.002


def _line(name: str, value: float, unit: str) -> None:
    print(f'{name}: {value:.4g} {unit}', flush=True)


def _workspace(geom: g.Geometry, n: int, rng: np.random.Generator) -> np.ndarray:
    out = []
    while len(out) < n:
        t = np.array([rng.uniform(-0.125, 0.125), rng.uniform(-0.125, 0.125),
                      rng.uniform(-0.1, 0.1), rng.uniform(-0.69, 0.69), rng.uniform(-0.26, 0.26),
                      rng.uniform(-0.4, 0.7), rng.uniform(0.3, 0.5), rng.uniform(-0.4, 0.7),
                      rng.uniform(0.3, 0.5)])
        lengths = g.cylinder_lengths(geom, t)
        if np.all(lengths >= geom.min_length_m) and np.all(lengths <= geom.max_length_m):
            out.append(lengths)
    return np.array(out)


def bench_kinematics(geom: g.Geometry, n: int = 5000) -> None:
    rng = np.random.default_rng(0)
    readings = _workspace(geom, 200, rng)
    solver = PamPogoKinematics(geom)
    cpu, wall = time.thread_time_ns, time.perf_counter_ns
    times = np.empty(n)
    walls = np.empty(n)
    for k in range(n):
        lengths = readings[k % len(readings)] + rng.normal(0.0, 5e-5, 10)   # sensor noise
        t0, w0 = cpu(), wall()
        solver.solve(lengths)
        times[k], walls[k] = cpu() - t0, wall() - w0
    _line('kinematics.solve_median_us', np.median(times) * 1e-3, 'us')
    _line('kinematics.solve_p99_us', np.percentile(times, 99) * 1e-3, 'us')
    _line('kinematics.solve_p99_wall_us', np.percentile(walls, 99) * 1e-3, 'us')
    clock = time.perf_counter
    est = KinematicsEstimator(geom)
    p = np.full(10, 1.6e5)
    base = readings[0]
    for k in range(n):
        lengths = base + rng.normal(0.0, 5e-5, 10)
        t0 = clock()
        est.update(k, lengths, p, p)
        times[k] = clock() - t0
    _line('kinematics.estimator_median_us', np.median(times) * 1e6, 'us')


def bench_controller(geom: g.Geometry, n: int = 5000) -> None:
    est = KinematicsEstimator(geom)
    task = np.array([0.02, -0.01, 0.01, 0.1, 0.05, 0.2, 0.4, -0.1, 0.38])
    p = np.full(10, 1.6e5)
    kin = est.update(0, g.cylinder_lengths(geom, task), p, p)
    ctl = Controller(geom, friction_compensation=0.8)
    ref = Reference(0, True, True, task + 0.01, np.zeros(9))
    clock = time.perf_counter
    times = np.empty(n)
    for k in range(n):
        ref.step = k
        t0 = clock()
        ctl.step(step=k, armed=True, kinematics_valid=True, vented=False,
                 position=kin.position, velocity=kin.velocity,
                 length_jacobian=kin.length_jacobian, cylinder_length=kin.cylinder_length_m,
                 cylinder_velocity=kin.cylinder_velocity_mps, force_measured=kin.cylinder_force_n,
                 pressure_a=p, pressure_b=p, supply_pa=4.0e5, reference=ref)
        times[k] = clock() - t0
    _line('controller.step_median_us', np.median(times) * 1e6, 'us')


def force_response(geom: g.Geometry, freq: float, amplitude: float, *, bias: float = 20.0,
                   cycles: int = 6, settle_s: float = 0.4) -> complex:
    """Net force / desired force (first harmonic) of a held cylinder (see the module doc)."""
    from pam_pogo_sim.sensors import CylinderSensors, SensorSettings
    rng = np.random.default_rng(1)
    bank = CylinderBank(geom)
    sensors = CylinderSensors(geom, rng, SensorSettings())
    tr = ForceTracker(geom)
    length = 0.5 * (geom.min_length_m + geom.max_length_m)
    zero = np.zeros(10)
    buf = [np.zeros(10) for _ in range(3)]
    n_settle, n = int(settle_s / DT), max(int(cycles / freq / DT), 200)
    t = np.arange(n_settle + n) * DT
    tw = np.maximum(t - settle_s, 0.0)
    on = t >= settle_s
    wave = np.where(on, np.sin(2 * np.pi * freq * tw), 0.0)
    rate = np.where(on, 2 * np.pi * freq * np.cos(2 * np.pi * freq * tw), 0.0)
    measured = np.empty(n_settle + n)
    for k in range(n_settle + n):
        sensors.sample(length, bank.p, buf[0], buf[1], buf[2])
        measured[k] = tr.net_force(buf[1], buf[2])[0]
        a, b = tr.command(np.full(10, bias + amplitude * wave[k]),
                          np.full(10, amplitude * rate[k]), buf[1], buf[2], length, zero)
        bank.step(length, zero, a, b, False, DT)
    tail = slice(n_settle + n // 3, None)
    e = np.exp(-2j * np.pi * freq * t[tail])
    return complex(((measured[tail] - bias) @ e) / (amplitude * wave[tail] @ e))


def bandwidth(geom: g.Geometry, amplitude: float, *, report: bool) -> float:
    freqs = [1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0, 50.0, 60.0, 80.0]
    gains = []
    for f in freqs:
        r = force_response(geom, f, amplitude)
        gains.append(abs(r))
        if report and f in (1.0, 5.0, 10.0, 20.0):
            _line(f'control.force_gain_db_at_{f:g}hz', 20 * np.log10(abs(r)), 'dB')
            _line(f'control.force_phase_deg_at_{f:g}hz', np.degrees(np.angle(r)), 'deg')
        if abs(r) < 1 / np.sqrt(2):
            break
    gains = np.array(gains)
    below = np.nonzero(gains < 1 / np.sqrt(2))[0]
    if below.size == 0:
        return float('inf')
    i = below[0]
    if i == 0:
        return freqs[0]
    # Interpolate the -3 dB crossing in log frequency between the bracketing points.
    f0, f1 = np.log(freqs[i - 1]), np.log(freqs[i])
    g0, g1 = 20 * np.log10(gains[i - 1]), 20 * np.log10(gains[i])
    return float(np.exp(f0 + (-3.0103 - g0) * (f1 - f0) / (g1 - g0)))


def bench_force(geom: g.Geometry) -> None:
    _line('control.force_bandwidth_hz', bandwidth(geom, 50.0, report=True), 'Hz')
    _line('control.force_bandwidth_100n_hz', bandwidth(geom, 100.0, report=False), 'Hz')


def _loop_run(subject: str, attached: bool, seconds: float) -> tuple[float, float, float, float]:
    from pam_pogo_control.protocol import ProtocolOptions
    from pam_pogo_core.walker import load_subject
    from pam_pogo_sim.physics import PlantSettings, make_plant
    geom = g.load_geometry()
    path = f'subjects/{subject}.yaml'
    # As in condition B: the trainers assist a walker with SCI (the protocol's teach level),
    # an unimpaired one walks alone.
    assist = ProtocolOptions().trainer_assist_teach if load_subject(path).strength < 1 else 0.0
    plant = make_plant(path, seed=1,
                       settings=PlantSettings(robot_attached=attached, trainer_assist=assist))
    plant.vented = not attached
    loop = ControlLoop(KinematicsEstimator(geom), Controller(geom, friction_compensation=0.8))
    n, skip = int(seconds / DT), int(3.0 / DT)
    y, rot = np.empty(n), np.empty(n)
    work_true = work_est = 0.0
    for k in range(n):
        o = plant.out
        est, c = loop.step(o, armed=not o.vented)
        plant.step(c.valve_a, c.valve_b)
        y[k], rot[k] = plant.out.position[1], plant.out.position[3]
        if k >= skip:
            work_true += plant.out.robot_power_w * DT
            work_est += est.cylinder_force_n[:6] @ est.cylinder_velocity_mps[:6] * DT

    def amp(s: np.ndarray) -> float:
        return 0.5 * float(np.percentile(s[skip:], 99) - np.percentile(s[skip:], 1))
    return amp(y), amp(rot), work_true, work_est


def bench_backdrive(subjects: list[str], seconds: float = 16.0) -> None:
    for subject in subjects:
        free = _loop_run(subject, False, seconds)
        bd = _loop_run(subject, True, seconds)
        _line(f'backdrive.{subject}.lateral_ratio', bd[0] / free[0], '1')
        _line(f'backdrive.{subject}.rotation_ratio', bd[1] / free[1], '1')
        _line(f'backdrive.{subject}.device_work_j', bd[2], 'J')
        _line(f'backdrive.{subject}.pressure_work_j', bd[3], 'J')


class _EchoGraph:
    """bench/loop_echo.py in place of the kinematics and controller processes."""

    def __init__(self, domain: int, logs: str, priorities: dict[str, int]) -> None:
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
        self.logs = Path(logs)
        self.priorities = priorities
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self) -> None:
        for role in ('kinematics', 'controller'):
            with open(self.logs / f'{role}_echo.log', 'w') as log:
                self.procs[role] = (subprocess.Popen(
                    [sys.executable, str(ROOT / 'bench' / 'loop_echo.py'), role, '--ros-args',
                     '-p', f'realtime_priority:={self.priorities.get(role, 0)}'],
                    env=self.env, stdout=log, stderr=subprocess.STDOUT))

    def stop(self) -> None:
        for p in self.procs.values():
            p.send_signal(signal.SIGINT)
        for p in self.procs.values():
            try:
                p.wait(5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def bench_latency(seconds: float = 10.0, rate_hz: float = 500.0, hops: bool = False,
                  echo: bool = False, realtime_priority: bool = True,
                  composed: bool = False) -> dict[str, float]:
    """The loop through the real nodes, or with ``echo`` through bench/loop_echo.py (figures
    named ``loop.echo_*``: the same chain with no computation, what this machine allows), or
    with ``composed`` through kinematics and controller in one process (graph_composed.yaml,
    figures ``loop.composed_*``). Returns the figures printed, by name.

    With ``realtime_priority`` every process runs at the SCHED_FIFO priority graph.yaml gives
    it in realtime mode, this one (standing in for the plant) at the plant's. The nodes'
    CPU time over the run (``loop.<node>_cpu_per_sample_us``; composed: the container's,
    ``loop.composed_cpu_per_sample_us``) is read from /proc."""
    from pam_pogo_common.realtime import set_process_fifo
    sys.path.insert(0, str(ROOT / 'test'))
    from pam_pogo_msgs.msg import (CylinderStates, KinematicState, ReferenceState, SafetyStatus,
                                   ValveCommands)
    from rostest_helpers import TestClient, bring_up_feeding, wait_matched

    from pam_pogo_common import qos
    from pam_pogo_core import topics
    from pam_pogo_common.launcher import load_graph
    geom = g.load_geometry()
    # This process publishes on the main thread and receives on the client's spin thread: with
    # Python's default 5 ms GIL switch interval one thread can hold the other off for 5 ms,
    # which this benchmark would then report as the loop's latency.
    sys.setswitchinterval(1e-4)
    domain = 1 + (os.getpid() * 7 + 5) % 100          # the allocation of test/conftest.py
    specs = load_graph('graph.yaml', only=['plant', 'kinematics', 'controller']).nodes
    prio = {n: (s.realtime_priority if realtime_priority else 0) for n, s in specs.items()}
    with tempfile.TemporaryDirectory() as logs:
        graph = (_EchoGraph(domain, logs, prio) if echo else
                 load_graph('graph_composed.yaml' if composed else 'graph.yaml',
                            domain_id=domain, only=['kinematics', 'controller'],
                            time_mode='realtime', log_dir=logs,
                            params={n: {'realtime_priority': prio[n]}
                                    for n in ('kinematics', 'controller')}))
        prefix = 'loop.echo_' if echo else 'loop.composed_' if composed else 'loop.'
        figures: dict[str, float] = {}

        def line(name: str, value: float, unit: str) -> None:
            figures[name] = float(value)
            _line(name, value, unit)
        graph.start()
        try:
            with TestClient('bench_control', domain_id=domain) as client:
                set_process_fifo(prio['plant'])      # the plant's scheduling, for all threads
                node = client.node
                pub = node.create_publisher(CylinderStates, topics.CYLINDER_STATES, qos.LOOP)
                safety = node.create_publisher(SafetyStatus, topics.SAFETY_STATUS, qos.LATCHED)
                # The replay node's backdrive references (the controller needs a reference
                # stream to activate): the one for step k goes out just before sample k.
                ref_pub = node.create_publisher(ReferenceState, topics.REFERENCE, qos.LOOP)
                ref = ReferenceState()
                sent: dict[int, float] = {}
                latency: list[float] = []
                first_hop: list[float] = []
                modes: list[bool] = []

                def on_kinematics(msg: KinematicState) -> None:
                    t = time.perf_counter()
                    t0 = sent.get(int(msg.step))
                    if t0 is not None:
                        first_hop.append(t - t0)

                def on_valves(msg: ValveCommands) -> None:
                    t = time.perf_counter()
                    t0 = sent.pop(int(msg.step), None)
                    if t0 is not None:
                        latency.append(t - t0)
                        modes.append(bool(np.any(np.asarray(msg.valve_a) != 0.0)))
                valves = node.create_subscription(ValveCommands, topics.VALVE_COMMANDS,
                                                  on_valves, qos.LOOP)
                if hops:   # one more reader of the kinematic state: only when asked
                    node.create_subscription(KinematicState, topics.KINEMATIC_STATE,
                                             on_kinematics, qos.LOOP)
                armed = SafetyStatus()
                armed.state = SafetyStatus.STATE_ARMED
                safety.publish(armed)
                rng = np.random.default_rng(2)
                msg = CylinderStates()
                msg.header.frame_id = 'pam_base'
                msg.supply_pressure_pa = geom.supply_pressure_pa
                msg.pressure_a_pa = np.full(10, 1.6e5)
                msg.pressure_b_pa = np.full(10, 1.6e5)
                if echo:
                    client.wait_for(lambda: pub.get_subscription_count() >= 1
                                    and valves.get_publisher_count() >= 1, 60.0,
                                    'the echo nodes to subscribe and publish')
                else:
                    # Managed nodes: configured, this client matched, then activated while the
                    # sample of an out-of-band step is fed (what their activation waits for).
                    graph.configure()
                    wait_matched(client, [pub, safety, ref_pub, valves])
                    prime = CylinderStates(step=10 ** 8, supply_pressure_pa=msg.supply_pressure_pa)
                    prime.length_m = g.cylinder_lengths(geom, np.array(
                        [0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.4, 0.1, 0.4]))

                    def feed() -> None:
                        ref_pub.publish(ReferenceState(step=10 ** 8))
                        pub.publish(prime)
                    bring_up_feeding(graph, feed, configure=False)
                period = 1.0 / rate_hz
                warmup = int(2.0 / period)
                n = warmup + int(seconds / period)
                task = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.4, 0.1, 0.4])
                start = time.perf_counter()
                cpu0: dict[str, float] = {}
                for k in range(n):
                    # The walker's lateral sway, so the solver does real work every sample.
                    task[1] = 0.03 * np.sin(2 * np.pi * 0.8 * k * DT)
                    task[3] = 0.1 * np.sin(2 * np.pi * 0.8 * k * DT + 1.0)
                    msg.step = k
                    ns = k * 2_000_000
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
                    msg.length_m = g.cylinder_lengths(geom, task) + rng.normal(0, 5e-5, 10)
                    due = start + k * period
                    while (now := time.perf_counter()) < due:
                        time.sleep(min(due - now, 0.0005))
                    if k == warmup:
                        cpu0 = _process_cpu(graph)
                        latency.clear()
                        first_hop.clear()
                        modes.clear()
                    ref.step = k
                    ref_pub.publish(ref)
                    sent[k] = time.perf_counter()
                    pub.publish(msg)
                cpu1 = _process_cpu(graph)
                time.sleep(0.5)
                lat = np.array(latency) * 1e3
                line(f'{prefix}latency_p50_ms', np.percentile(lat, 50), 'ms')
                line(f'{prefix}latency_p99_ms', np.percentile(lat, 99), 'ms')
                # Where the time goes: sensor sample -> kinematic state seen here (first hop,
                # through the kinematics process), and how many states never came back.
                if hops and first_hop:
                    hop = np.array(first_hop) * 1e3
                    line(f'{prefix}kinematics_hop_p50_ms', np.percentile(hop, 50), 'ms')
                    line(f'{prefix}kinematics_hop_p99_ms', np.percentile(hop, 99), 'ms')
                    line(f'{prefix}kinematics_answered_fraction', hop.size / (n - warmup), '1')
                line(f'{prefix}answered_fraction', lat.size / (n - warmup), '1')
                line(f'{prefix}active_commands_fraction', np.mean(modes) if modes else 0.0, '1')
                for proc, t in cpu1.items():
                    if proc in cpu0:
                        name = proc.replace('loop', 'composed') if composed else proc
                        what = name.replace('_main', '_main_thread')
                        per_sample = (t - cpu0[proc]) / (n - warmup) * 1e6
                        line(f'{prefix if echo else "loop."}{what}_cpu_per_sample_us',
                             per_sample, 'us')
        finally:
            set_process_fifo(0)
            graph.stop()
    return figures


def _cpu_s(stat: Path) -> float:
    """User + system CPU seconds of a /proc stat file (a process's or one thread's)."""
    fields = stat.read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _process_cpu(graph: Any) -> dict[str, float]:
    """CPU seconds so far of each of the graph's processes (all threads; ``<name>_main``: its
    main thread alone, the executor and the callbacks: the rest is the middleware's)."""
    out: dict[str, float] = {}
    procs = getattr(graph, 'procs', {})
    seen: set[int] = set()
    for name, proc in procs.items():
        if proc.pid in seen or proc.poll() is not None:
            continue
        seen.add(proc.pid)
        key = graph.process_of(name) if hasattr(graph, 'process_of') else name
        try:
            out[key] = _cpu_s(Path(f'/proc/{proc.pid}/stat'))
            out[f'{key}_main'] = _cpu_s(Path(f'/proc/{proc.pid}/task/{proc.pid}/stat'))
        except OSError:
            continue
    return out


_STALL_PROBE = '''
import os, sys, time
os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
T, gaps, t0 = float(sys.argv[1]), [], time.perf_counter()
last = t0
while last - t0 < T:
    now = time.perf_counter()
    if now - last > 5e-4:
        gaps.append(now - last)
    last = now
print(len([g for g in gaps if g > 2e-3]) / T, 1e3 * max(gaps, default=0.0), sum(gaps) / T)
'''


def bench_platform(seconds: float = 5.0) -> None:
    """How often this machine takes the CPU away from a running thread: one process spins on
    the clock and counts the gaps (an idle 2-core machine, nothing else of ours running)."""
    out = subprocess.run([sys.executable, '-c', _STALL_PROBE, str(seconds)], check=True,
                         capture_output=True, text=True).stdout.split()
    rate, worst, lost = (float(v) for v in out)
    _line('platform.stalls_over_2ms_per_s', rate, '1/s')
    _line('platform.stall_max_ms', worst, 'ms')
    _line('platform.time_lost_fraction', lost, '1')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--quick', action='store_true',
                        help='backdrive figures for UNI1 only (else UNI1, SCI1, SCI3)')
    parser.add_argument('--no-latency', action='store_true', help='skip the multi-process loop')
    parser.add_argument('--latency-only', action='store_true', help='only the multi-process loop')
    parser.add_argument('--hops', action='store_true',
                        help='also time the first hop (one more reader of the kinematic state)')
    parser.add_argument('--normal-scheduling', action='store_true',
                        help="the latency loop without graph.yaml's real-time priorities")
    parser.add_argument('--rate', type=float, default=500.0,
                        help='sample rate of the latency loop [Hz] (the plant: 500)')
    args = parser.parse_args()

    def latency() -> None:
        # The loop (one process per node, then composed), the same chain through do-nothing
        # stand-ins, and the machine's own stalls, all in this one run.
        rt = not args.normal_scheduling
        loop = bench_latency(rate_hz=args.rate, hops=args.hops, realtime_priority=rt)
        composed = bench_latency(rate_hz=args.rate, hops=args.hops, realtime_priority=rt,
                                 composed=True)
        echo = bench_latency(rate_hz=args.rate, hops=args.hops, echo=True,
                             realtime_priority=rt)
        floor = echo['loop.echo_latency_p99_ms']
        _line('loop.overhead_ratio_p99', loop['loop.latency_p99_ms'] / floor, '1')
        _line('loop.composed_overhead_ratio_p99', composed['loop.composed_latency_p99_ms'] / floor,
              '1')
        bench_platform()

    if args.latency_only:
        latency()
        return
    geom = g.load_geometry()
    bench_kinematics(geom)
    bench_controller(geom)
    bench_force(geom)
    bench_backdrive(['UNI1'] if args.quick else ['UNI1', 'SCI1', 'SCI3'])
    if not args.no_latency:
        latency()


if __name__ == '__main__':
    main()
