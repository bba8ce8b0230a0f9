"""One synchronized replay with the assistance of :mod:`pam_pogo_core.assist`, in process.

Teach (backdrive, trainers assisting), then synchronized PAM replay without trainers, with a
chosen assistance (``fixed`` | ``adaptive``), gain schedule and walker events (a scenario file
of :mod:`pam_pogo_core.walker_events`, set when the replay has settled). The run is the
workcell's own logic in lockstep (:class:`~pam_pogo_control.inprocess.InProcessWorkcell`,
graph.yaml's parameters), so what it shows is what the graph does. Used by
``bench/bench_assist.py`` and the tests; :func:`run_assist` returns per-cycle assistance, the
robot-walker phase lag and where in the cycle the robot's power goes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pam_pogo_core import topics
from pam_pogo_core.analysis.signals import circular_sd, robot_walker_lag, walker_cycle_starts
from pam_pogo_core.replay import ModeRequest
from pam_pogo_core.timing import SAMPLE_PERIOD_S

PHASE_BINS = 10


@dataclass
class AssistRunOptions:
    """What to run (module docstring). ``subject``: a subject file (config name or path)."""

    subject: str = 'subjects/SCI2.yaml'
    seed: int = 1
    teach_s: float = 20.0
    teach_trainer_assist: float = 0.6
    settle_s: float = 10.0
    replay_s: float = 60.0
    assist: str = 'fixed'
    gain_schedule: str = ''
    scenario: str = ''
    replay_params: dict[str, Any] = field(default_factory=dict)


@dataclass
class AssistRun:
    """Per replay cycle (from /pam/assist) and per step of the replay window after settling."""

    cycle_t: np.ndarray            # sim time of each cycle boundary [s] (0 = replay start)
    mean_level: np.ndarray         # level over the adapting axes for the cycle starting there
    pattern_error: np.ndarray      # the finished cycle's shape error (relative to half-range)
    level: np.ndarray              # (n, 9)
    error: np.ndarray              # (n, 9) the finished cycle's shape error per axis
    schedule: list[str]            # schedule in force per boundary
    strength: np.ndarray           # (n,) the walker's strength factor at each boundary
    lag_sd: float                  # robot-walker phase-lag SD over the walker's cycles [cycle]
    lag_t: np.ndarray              # start of each walker cycle in the window [s since replay]
    lag: np.ndarray                # robot-walker lag wrap(phase - T_rep) there [cycle]
    phase_work_j: np.ndarray       # (PHASE_BINS,) robot work into the body per cycle per bin [J]
    axis_phase_work_j: np.ndarray  # (PHASE_BINS, 9) the same per task axis (force x velocity)
    cycles: int                    # walker cycles in the window

    def window(self, t0: float, t1: float) -> np.ndarray:
        """Boundaries with t0 <= t < t1 (seconds since the replay started)."""
        return (self.cycle_t >= t0) & (self.cycle_t < t1)


class _Recorder:
    """The workcell's recorder: what the study needs, by step."""

    def __init__(self) -> None:
        self.cell: Any = None          # the workcell, once built (its walker's strength)
        self.assist: list[tuple] = []
        self.gt: list[tuple[float, float, float]] = []
        self.axis_power: list[np.ndarray] = []
        self.t_rep: list[float] = []
        self.on = False

    def record(self, topic: str, msg: Any, log_ns: int) -> None:
        if topic == topics.ASSIST:
            cell = self.cell
            strength = cell.plant.walker.strength_factor if cell is not None else 1.0
            self.assist.append((msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec,
                                float(msg.mean_level), float(msg.pattern_error),
                                np.array(msg.level), msg.gain_schedule, float(strength),
                                np.array(msg.error)))
        elif not self.on:
            return
        elif topic == topics.GROUND_TRUTH:
            self.gt.append((msg.gait_phase, msg.robot_power_w,
                            msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec))
            self.axis_power.append(np.asarray(msg.robot_task_force) * np.asarray(msg.velocity))
        elif topic == topics.GAIT_PHASE:
            self.t_rep.append(msg.t_rep)


def run_assist(opts: AssistRunOptions) -> AssistRun:
    """Run one study (module docstring). Raises RuntimeError if the workcell vents."""
    from pam_pogo_common.launcher import load_graph
    from pam_pogo_control.inprocess import InProcessWorkcell, node_parameters
    params = {'plant': {'subject_file': opts.subject, 'seed': opts.seed,
                        'footswitch_glitch_rate_hz': 0.0},
              'replay': dict(opts.replay_params)}
    graph = load_graph('graph.yaml', domain_id=0, params=params, time_mode='lockstep')
    rec = _Recorder()
    cell = rec.cell = InProcessWorkcell(node_parameters(graph, keep_hold=False), rec)
    steps = lambda s: int(round(s / SAMPLE_PERIOD_S))  # noqa: E731

    def run(seconds: float) -> None:
        cell.advance_to(cell.step + steps(seconds))
        if cell.tripped is not None:
            raise RuntimeError(f'safety vented: {cell.tripped.name} ({cell.tripped.message})')

    def mode(**kw: Any) -> None:
        ok, message = cell.set_mode(ModeRequest(**kw))
        if not ok:
            raise RuntimeError(f'set_mode {kw} refused: {message}')

    cell.advance_to(1)
    ok, message = cell.reset()
    if not ok:
        raise RuntimeError(f'/safety/reset refused: {message}')
    cell.set_plant({'walker.trainer_assist': opts.teach_trainer_assist})
    mode(mode='teach', pogo=False)
    run(opts.teach_s)
    mode(mode='backdrive')
    cell.set_plant({'walker.trainer_assist': 0.0})
    t_start = cell.now_s
    mode(mode='replay', assist=opts.assist, gain_schedule=opts.gain_schedule)
    run(opts.settle_s)
    if opts.scenario:
        cell.set_plant({'walker.scenario_file': opts.scenario})
    rec.on = True
    run(opts.replay_s)
    gt = np.array(rec.gt)
    t_rep = np.array(rec.t_rep)
    n = min(len(gt), len(t_rep))
    gt, t_rep = gt[:n], t_rep[:n]
    lags = robot_walker_lag(gt[:, 0], t_rep)
    lag_t = gt[walker_cycle_starts(gt[:, 0]), 2] - t_start
    bins = np.minimum((gt[:, 0] * PHASE_BINS).astype(int), PHASE_BINS - 1)
    work = np.bincount(bins, weights=gt[:, 1] * SAMPLE_PERIOD_S, minlength=PHASE_BINS)
    ap = np.array(rec.axis_power[:n]).reshape(-1, 9) * SAMPLE_PERIOD_S
    axis_work = np.stack([np.bincount(bins, weights=ap[:, j], minlength=PHASE_BINS)
                          for j in range(9)], axis=1)
    cycles = max(1, int(np.count_nonzero(np.diff(gt[:, 0]) < -0.5)))
    a = rec.assist
    return AssistRun(
        cycle_t=np.array([x[0] for x in a]) - t_start, mean_level=np.array([x[1] for x in a]),
        pattern_error=np.array([x[2] for x in a]),
        level=np.array([x[3] for x in a]).reshape(-1, 9),
        error=np.array([x[6] for x in a]).reshape(-1, 9), schedule=[x[4] for x in a],
        strength=np.array([x[5] for x in a]), lag_sd=circular_sd(lags), lag_t=lag_t, lag=lags,
        phase_work_j=work / cycles, axis_phase_work_j=axis_work / cycles, cycles=cycles)
