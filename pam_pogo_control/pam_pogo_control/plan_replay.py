"""``pam-pogo plan --replay``: a plan replayed by the workcell, and the leg under the pelvis PAM
achieved (issue "From plan to robot").

The loop closed in simulation, in four steps:

1. the case is planned and exported (:func:`pam_pogo_core.planner.cli.plan`);
2. the in-process workcell (:mod:`pam_pogo_control.inprocess`, the nodes' own logic) replays
   the exported reference with a simulated subject strapped in: PAM attached, armed, the
   reference loaded as ``/replay/load_reference`` loads it, ``SetMode replay`` without
   synchronization (the plan has its own timing; a paralyzed leg gives no steps to follow)
   and without POGO, for a number of cycles after settling; the session is recorded as the
   recorder records one (a rosbag2 MCAP bag);
3. the bag is read back: per sample the measured pelvis (``/pam/kinematic_state``) minus the
   reference PAM was tracking (``/pam/reference``), at the replay phase of
   ``/pam/gait_phase``; the samples inside the plan's swing give the achieved pelvis;
4. that pelvis drives the planner's passive-leg rollout
   (:mod:`pam_pogo_core.planner.achieved`), beside the planned one: does the leg still swing
   to heel strike?

The simulated subject is a walker of the workcell's model (``config/subjects``), not the
planner's flaccid leg: it only loads PAM the way a person in the belt does; the leg's answer
is the planner's model, as in the paper.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pam_pogo_control.inprocess import (InProcessDriver, InProcessRecorder, InProcessWorkcell,
                                        node_parameters)
from pam_pogo_control.protocol import (ProtocolError, ProtocolOptions, session_graph,
                                       subject_path)
from pam_pogo_core import topics as names
from pam_pogo_core.analysis.session import load_session
from pam_pogo_core.errors import PamPogoError
from pam_pogo_core.phase import MeanTrajectory
from pam_pogo_core.planner import cli as plan_cli
from pam_pogo_core.planner.achieved import achieved_rollout, swing_times
from pam_pogo_core.planner.problem import Rollout
from pam_pogo_core.planner.solve import table5
from pam_pogo_core.timing import SAMPLE_PERIOD_S, step_ns

#: The plan's label on the session events around the replayed cycles.
LABEL = 'plan_replay'
_POSE = slice(0, 5)          # PAM's axes of the task vector


def replay_reference(reference: Path, session: Path, *, subject: str = 'SCI1',
                     subject_file: Path | None = None, seed: int = 1, cycles: int = 8,
                     settle_cycles: int = 2, progress: bool = True) -> Path:
    """Replay an exported plan in process and record the session; returns the bag's path.

    Raises:
        ProtocolError: the reference is refused (load or SetMode, with the reason), the
            workcell does not arm, or the safety monitors vent during the replay.
        FileExistsError: ``session`` exists and is not empty.
    """
    session = Path(session)
    if session.exists() and any(session.iterdir()):
        raise FileExistsError(f'{session} exists and is not empty (sessions are never '
                              'overwritten)')
    session.mkdir(parents=True, exist_ok=True)
    opts = ProtocolOptions(subject=subject, subject_file=subject_file, seed=seed, out=session,
                           engine='inprocess')
    params = node_parameters(session_graph(opts, session / 'logs'), keep_hold=False)
    period = MeanTrajectory.load(reference).period_s
    recorder = InProcessRecorder()
    cell = InProcessWorkcell(params, recorder)
    driver = InProcessDriver(cell, opts, progress=progress)
    node_params = {f'/{name}': values for name, values in params.items()}
    bag_path = (session / 'bag').resolve()
    driver.wait_sim(SAMPLE_PERIOD_S, 'starting')
    recorder.start(bag_path, step_ns(cell.step), subject=subject,
                   notes=json.dumps({'plan_reference': str(reference), 'seed': seed,
                                     'cycles': cycles}),
                   parameters=node_params, recorder_params=params.get('recorder', {}))
    try:
        driver.set_plant(robot_attached=True, pogo_attached=False, walker__trainer_assist=0.0)
        driver.wait_sim(0.5, 'attaching PAM')
        driver.arm()
        driver.set_mode('backdrive')
        ok, message = cell.replay.load(str(reference))
        if not ok:
            raise ProtocolError(f'/replay/load_reference refused: {message}')
        driver.event('load_reference', str(reference), message)
        driver.set_mode('replay', sync=False, pogo=False)
        driver.wait_sim(settle_cycles * period, 'settling')
        driver.event('condition_start', LABEL, {'reference': str(reference)})
        driver.wait_sim(cycles * period, 'replaying the plan')
        driver.event('condition_end', LABEL, {'reference': str(reference)})
        driver.set_mode('backdrive')
    finally:
        driver.trigger(names.OPERATOR_VENT)
        recorder.stop(node_params)
    return bag_path


@dataclass
class AchievedPelvis:
    """The replayed cycles' samples: replay phase and achieved-minus-reference pelvis pose."""

    phase: np.ndarray          # (n,) replay phase T_rep in [0, 1)
    error: np.ndarray          # (n, 5) x, y, z [m], rotation, obliquity [rad]
    reference: np.ndarray      # (n, 5) the reference PAM tracked
    cycles: float              # replayed cycles in the window


def achieved_pelvis(bag: Path) -> AchievedPelvis:
    """Read the replayed window of a plan-replay bag (between the ``plan_replay`` events).

    Each reference sample (stamped for the step it is for) is paired with the measured pose
    and the gait phase stamped with the same step: the replay node computes the reference of
    step k + 1 after advancing its timer, so the phase message of k + 1 carries the T_rep it
    was taken at (``fill_phase_and_reference``).

    Raises:
        pam_pogo_core.errors.AnalysisError: unreadable bag, or no replayed window in it.
    """
    from pam_pogo_core.errors import AnalysisError

    s = load_session(bag, topics=(names.KINEMATIC_STATE, names.REFERENCE, names.GAIT_PHASE))
    starts = [e.t for e in s.events if e.kind == 'condition_start' and e.label == LABEL]
    ends = [e.t for e in s.events if e.kind == 'condition_end' and e.label == LABEL]
    if not starts or not ends:
        raise AnalysisError(f'{bag}: no {LABEL} window (condition_start/_end events)')
    kin = s.series[names.KINEMATIC_STATE].window(starts[0], ends[-1])
    ref = s.series[names.REFERENCE].window(starts[0], ends[-1])
    ph = s.series[names.GAIT_PHASE]
    key = lambda t: np.round(np.asarray(t) / SAMPLE_PERIOD_S).astype(np.int64)  # noqa: E731
    k_kin, k_ref, k_ph = key(kin.t), key(ref.t), key(ph.t)
    common, i_kin, i_ref = np.intersect1d(k_kin, k_ref, return_indices=True)
    common, j, i_ph = np.intersect1d(common, k_ph, return_indices=True)
    i_kin, i_ref = i_kin[j], i_ref[j]
    active = ref['pam_active'][i_ref].astype(bool) & kin['valid'][i_kin].astype(bool) & \
        ph['replaying'][i_ph].astype(bool)
    if np.count_nonzero(active) < 50:
        raise AnalysisError(f'{bag}: fewer than 50 replayed samples in the {LABEL} window')
    pos = kin['position'][i_kin][active][:, _POSE]
    reference = ref['position'][i_ref][active][:, _POSE]
    phase = ph['t_rep'][i_ph][active]
    turns = np.count_nonzero(np.diff(phase) < -0.5)
    return AchievedPelvis(phase, pos - reference, reference, float(turns))


@dataclass
class SwingComparison:
    """Planned and achieved swings of one plan."""

    planned: Rollout
    achieved: Rollout
    planned_table5: dict
    achieved_table5: dict
    pelvis_rms: np.ndarray         # (5,) RMS achieved minus the reference PAM tracked
    plan_rms: np.ndarray           # (5,) RMS achieved minus the planned pelvis (what the leg got)
    samples: int


def planned_pose(out: plan_cli.PlanOutput, t: np.ndarray) -> np.ndarray:
    """The planned pelvis pose (n, 5) at swing times t, in the exported reference's terms
    (the midline and the cycle-mean translation taken off as ``export.planned_cycle`` does;
    the reference itself differs from it by the closure ramp, mm; the export's report, not a
    second build of the cycle)."""
    from pam_pogo_core.geometry import load_geometry
    from pam_pogo_core.planner.export import task_vectors

    planner, roll, report = out.planner, out.result.rollout, out.export
    geom = load_geometry()
    q = np.stack([np.interp(t, roll.t, roll.q[:, j]) for j in range(roll.q.shape[1])], axis=1)
    pose = (task_vectors(q, planner.reference.stance_leg(t), planner.model, geom)
            - report.midline)[:, _POSE]
    pose[:, :3] -= report.translation_mean_m
    return pose


def compare_swings(out: plan_cli.PlanOutput, pelvis: AchievedPelvis) -> SwingComparison:
    """The passive leg's swing under the planned and under the achieved pelvis (the achieved
    pose minus the planned one, so the closure ramp PAM was given counts too)."""
    planner, result = out.planner, out.result
    problem = planner.problems[result.case]
    traj = MeanTrajectory.load(out.reference_path)
    t = swing_times(pelvis.phase, traj.period_s, traj.heel_strike_phase,
                    planner.reference.t_f)
    inside = np.isfinite(t)
    achieved_pose = pelvis.reference[inside] + pelvis.error[inside]
    off_plan = achieved_pose - planned_pose(out, t[inside])
    achieved = achieved_rollout(problem, result.theta, result.rollout, t[inside], off_plan)
    ref_q = planner.reference.q(result.rollout.t)
    err = pelvis.error[inside]
    return SwingComparison(result.rollout, achieved,
                           table5(result.rollout, ref_q, planner.reference.qf),
                           table5(achieved, ref_q, planner.reference.qf),
                           np.sqrt(np.mean(err * err, axis=0)),
                           np.sqrt(np.mean(off_plan * off_plan, axis=0)),
                           int(np.count_nonzero(inside)))


def format_comparison(c: SwingComparison) -> str:
    """Table 5's error columns for the planned and the achieved pelvis."""
    from pam_pogo_core.planner.solve import SWING_JOINT_LABELS
    def rms_text(rms: np.ndarray) -> str:
        return (f'x {1000 * rms[0]:.1f} mm, y {1000 * rms[1]:.1f} mm, z {1000 * rms[2]:.1f} mm, '
                f'rotation {np.rad2deg(rms[3]):.2f} deg, obliquity {np.rad2deg(rms[4]):.2f} deg')

    lines = [f'pelvis PAM achieved over the swing ({c.samples} samples), RMS against the '
             f'reference it tracked: {rms_text(c.pelvis_rms)}',
             f'  against the plan: {rms_text(c.plan_rms)}',
             'swing joint                            |q_f| planned  achieved   '
             '|q(t)|avg planned  achieved [deg]']
    p, a = c.planned_table5, c.achieved_table5
    for i, label in enumerate(SWING_JOINT_LABELS):
        lines.append(f'  {label:<38} {p["final_error_deg"][i]:8.1f} {a["final_error_deg"][i]:9.1f}'
                     f' {p["mean_error_deg"][i]:14.1f} {a["mean_error_deg"][i]:9.1f}')
    lines.append(f'  mean of q6..q10                        {np.mean(p["final_error_deg"]):8.1f} '
                 f'{np.mean(a["final_error_deg"]):9.1f} {np.mean(p["mean_error_deg"]):14.1f} '
                 f'{np.mean(a["mean_error_deg"]):9.1f}')
    lines.append(f'  deepest toe/heel below the ground [mm] '
                 f'{1000 * p["max_ground_penetration_m"]:8.1f} '
                 f'{1000 * a["max_ground_penetration_m"]:9.1f}')
    if p.get('floor_contact_s') is not None:
        lines.append(f'  foot on the floor [ms of the swing]     {1000 * p["floor_contact_s"]:8.0f} '
                     f'{1000 * a["floor_contact_s"]:9.0f}')
    return '\n'.join(lines)


def write_comparison_plot(out: plan_cli.PlanOutput, c: SwingComparison, pelvis: AchievedPelvis,
                          path: Path) -> Path:
    """Planned vs achieved pelvis (rotation, obliquity, translations) over the swing, and the
    leg's swing from each (toe path, side view; knee and hip angles)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    model = out.planner.problems[out.result.case].model
    t = c.planned.t
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    for ax, j, label in ((axes[0, 0], 3, 'rotation q4'), (axes[0, 1], 4, 'obliquity q5')):
        ax.plot(t, np.rad2deg(c.planned.q[:, j]), color='C0', label='planned')
        ax.plot(t, np.rad2deg(c.achieved.q[:, j]), color='C3', label='achieved by PAM')
        ax.set(title=f'pelvis {label}', xlabel='swing time [s]', ylabel='deg')
        ax.legend(fontsize=8)
    ax = axes[0, 2]
    for j, (label, col) in enumerate((('x forward', 'C0'), ('y up', 'C2'), ('z right', 'C1'))):
        ax.plot(t, 1000 * (c.achieved.q[:, j] - c.planned.q[:, j]), color=col, label=label)
    ax.set(title='stance hip: achieved minus planned', xlabel='swing time [s]', ylabel='mm')
    ax.legend(fontsize=8)
    toe_p = model.trajectory_points(c.planned.q, ('toe', 'heel'))
    toe_a = model.trajectory_points(c.achieved.q, ('toe', 'heel'))
    ax = axes[1, 0]
    ax.plot(t, 1000 * (toe_p[:, 0, 1] - c.planned.y_ground), color='C0', label='toe, planned')
    ax.plot(t, 1000 * (toe_a[:, 0, 1] - c.planned.y_ground), color='C3', label='toe, achieved')
    ax.plot(t, 1000 * (toe_p[:, 1, 1] - c.planned.y_ground), '--', color='C0', lw=0.8,
            label='heel, planned')
    ax.plot(t, 1000 * (toe_a[:, 1, 1] - c.planned.y_ground), '--', color='C3', lw=0.8,
            label='heel, achieved')
    ax.axhline(0.0, color='k', lw=0.8)
    ax.set(title='swing foot height above the ground', xlabel='swing time [s]', ylabel='mm')
    ax.legend(fontsize=8)
    for ax, j, label in ((axes[1, 1], 7, 'swing hip flexion q8'), (axes[1, 2], 8,
                                                                      'swing knee q9')):
        ref = out.planner.reference.q(t)[:, j]
        ax.plot(t, np.rad2deg(ref), ':', color='0.4', label='normative')
        ax.plot(t, np.rad2deg(c.planned.q[:, j]), color='C0', label='planned pelvis')
        ax.plot(t, np.rad2deg(c.achieved.q[:, j]), color='C3', label='achieved pelvis')
        ax.set(title=label, xlabel='swing time [s]', ylabel='deg')
        ax.legend(fontsize=8)
    fig.suptitle(f'case {out.result.case}: the leg under the planned pelvis and under the pelvis '
                 f'PAM achieved ({pelvis.cycles:.0f} replayed cycles)')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    parser = plan_cli.build_parser()
    g = parser.add_argument_group('closing the loop (--replay)')
    g.add_argument('--replay', action='store_true',
                   help='replay the exported plan on the in-process workcell, read the pelvis '
                        'PAM achieved from the bag and swing the leg with it')
    g.add_argument('--subject', default='SCI1',
                   help='simulated subject in the belt (config/subjects; default SCI1)')
    g.add_argument('--subject-file', type=Path, default=None,
                   help='a subject file anywhere (the subject is then its id)')
    g.add_argument('--seed', type=int, default=1, help='plant seed (default 1)')
    g.add_argument('--cycles', type=int, default=8,
                   help='replayed cycles recorded after settling (default 8)')
    return parser


def _replay_subject(args: argparse.Namespace) -> Path | None:
    """Check the subject before anything is planned or written; returns the --subject-file
    (absolute) or None, and sets ``args.subject`` to the file's id."""
    from pam_pogo_core.walker import load_subject
    if args.subject_file is None:
        person = subject_path(ProtocolOptions(subject=args.subject))
        if not person.is_file():
            raise FileNotFoundError(f'subject {args.subject}: no file {person} (a subject of '
                                    'config/subjects, or --subject-file PATH)')
        return None
    path = Path(args.subject_file).expanduser().resolve()
    if not path.is_file():
        raise FileNotFoundError(f'--subject-file {args.subject_file}: no such file')
    args.subject = load_subject(path).id
    return path


def main(argv: list[str] | None = None) -> int:
    """``pam-pogo plan --case N [...] [--replay [--subject S] [--cycles N]]``.

    With ``--replay --force`` the new replay is recorded beside the old one
    (``caseN_replay.partial``) and only replaces it when it succeeded; a failed one is kept
    there for a look, the old one untouched.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    plan_cli.check_args(parser, args)
    if args.cycles < 1:
        parser.error('--cycles must be >= 1')
    try:
        if args.replay:
            subject_file = _replay_subject(args)
            out_dir, _ = plan_cli.output_files(args)
            session = out_dir / f'case{args.case}_replay'
            outputs = [session, out_dir / f'case{args.case}_replay.png',
                       out_dir / f'case{args.case}_replay.json']
            existing = [str(f) for f in outputs if f.exists()]
            if existing and not args.force:
                raise FileExistsError(f'refusing to overwrite {", ".join(existing)} (use '
                                      '--force or another --out)')
        out = plan_cli.plan(args)
        if not args.replay:
            return 0
        partial = session.with_name(session.name + '.partial')
        if partial.exists():
            shutil.rmtree(partial)          # a failed attempt of an earlier run
        print(f'replaying the plan on the in-process workcell, subject {args.subject} ...',
              flush=True)
        try:
            bag = replay_reference(out.reference_path, partial, subject=args.subject,
                                   subject_file=subject_file, seed=args.seed,
                                   cycles=args.cycles, progress=not args.quiet)
        except (ProtocolError, PamPogoError):
            print(f'pam-pogo plan: the failed replay\'s bag is kept in {partial}',
                  file=sys.stderr)
            raise
        if session.exists():
            shutil.rmtree(session)
        partial.rename(session)
        bag = session / 'bag'
        pelvis = achieved_pelvis(bag)
        comparison = compare_swings(out, pelvis)
        print(format_comparison(comparison))
        png = write_comparison_plot(out, comparison, pelvis, outputs[1])
        axes = ('x_m', 'y_m', 'z_m', 'rotation_rad', 'obliquity_rad')
        doc: dict[str, Any] = {
            'case': args.case, 'subject': args.subject, 'seed': args.seed, 'bag': str(bag),
            'plan': str(out.files[2]), 'replayed_cycles': pelvis.cycles,
            'swing_samples': comparison.samples,
            'pelvis_rms_error': dict(zip(axes, comparison.pelvis_rms.tolist())),
            'pelvis_rms_off_plan': dict(zip(axes, comparison.plan_rms.tolist())),
            'planned': plan_cli._jsonable(comparison.planned_table5),
            'achieved': plan_cli._jsonable(comparison.achieved_table5)}
        outputs[2].write_text(json.dumps(doc, indent=2) + '\n', encoding='utf-8')
        for f in (bag, png, outputs[2]):
            print(f'wrote {f}')
    except (PamPogoError, ProtocolError, OSError) as exc:
        print(f'pam-pogo plan: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
