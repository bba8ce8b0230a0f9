"""``pam-pogo plan``: plan pelvic motion that swings a paralyzed leg (Wang et al. 2005).

Runs one of the paper's four cases or the device-feasible case 5 (``config/planner/cases.yaml``),
prints the Table 5 quantities and how the plan fits PAM (SetMode's workspace check, the
stance-hip torques against PAM's force capability), writes the gait plots (side, front and top
views with stick figures, as Figs. 4-7) and the joint trajectories as PNG, the numbers as JSON,
and the planned pelvic motion as a replay reference (.npz) that ``/replay/load_reference``
accepts. ``--hat lumbar`` plans with the discussion's lumbar-joint HAT instead of the case's.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pam_pogo_core.errors import PamPogoError
from pam_pogo_core.geometry import load_geometry
from pam_pogo_core.planner.device import device_report
from pam_pogo_core.planner.export import ExportReport, export_reference
from pam_pogo_core.planner.model import HATS, HumanModel
from pam_pogo_core.planner.normative import NormativeGait, SwingReference
from pam_pogo_core.planner.passive import load_passive_params
from pam_pogo_core.planner.problem import GROUNDS, SwingProblem, load_cases
from pam_pogo_core.planner.solve import METHODS, SWING_JOINT_LABELS, PlanResult, solve, table5

_PAPER_TABLE5 = {   # Wang et al. 2005, Table 5: (tau4 max, min, tau5 max, min), |q_f|, |q(t)|avg
    1: ((0.0, 0.0, 0.0, 0.0), (10.7, 29.5, 1.2, 16.0, 3.6), (2.0, 6.3, 11.9, 15.9, 7.2)),
    2: ((5.9, -3.9, -18.0, -154.1), (0, 0, 0, 0, 0), (3.0, 11.8, 2.4, 4.8, 3.9)),
    3: ((530.0, -414.5, 2884.3, -2022.3), (2.7, 0.6, 4.1, 8.0, 0.9), (18.2, 26.4, 11.3, 17.8, 8.1)),
    4: ((530.9, -793.6, 2576.0, -3016.8), (2.8, 1.6, 2.3, 2.5, 4.4), (14.3, 16.9, 6.3, 11.0, 7.2)),
}


@dataclass
class Planner:
    """Everything a case needs, loaded once from ``config/planner``."""

    model: HumanModel
    reference: SwingReference
    problems: dict[int, SwingProblem]

    @classmethod
    def load(cls, hat: str | None = None, ground: str | None = None) -> Planner:
        """Load the model, the normative reference and every case.

        Args:
            hat: plan every case with this HAT (``'rigid'`` or ``'lumbar'``) instead of its
                configured one.
            ground: likewise the ground (``'penalty'`` or ``'contact'``).
        """
        model = HumanModel()
        passive = load_passive_params()
        numerics, cases = load_cases(model.params.l_hip_m)
        if hat is not None:
            cases = {n: replace(c, hat=hat) for n, c in cases.items()}
        if ground is not None:
            cases = {n: replace(c, ground=ground) for n, c in cases.items()}
        reference = NormativeGait().swing_reference(
            numerics.swing_duration_s, model=model, swing_start=numerics.swing_start,
            contact_closure=numerics.contact_closure,
            initial_swing_velocity=numerics.initial_swing_velocity)
        models = {'rigid': model}
        for c in cases.values():
            if c.hat not in models:
                models[c.hat] = HumanModel(model.params, c.hat)
        problems = {n: SwingProblem(models[c.hat], passive, reference, c, numerics)
                    for n, c in cases.items()}
        return cls(model, reference, problems)


def run_case(planner: Planner, case: int, *, max_iter: int = 100, method: str = 'gauss-newton',
             progress=print) -> tuple[PlanResult, dict]:
    """Solve one case and return its result with the Table 5 summary."""
    problem = planner.problems[case]
    result = solve(problem, max_iter=max_iter, method=method, progress=progress)
    ref_q = planner.reference.q(result.rollout.t)
    return result, table5(result.rollout, ref_q, planner.reference.qf)


def format_table5(case: int, summary: dict) -> str:
    """The Table 5 block for one case, next to the paper's values."""
    paper_tau, paper_qf, paper_avg = _PAPER_TABLE5.get(case, (None, None, None))
    lines = [f'Table 5, case {case}                         this run      paper']
    for key, label, i in (('tau4_max', 'stance hip rotation  tau4 max [N m]', 0),
                          ('tau4_min', '                     tau4 min [N m]', 1),
                          ('tau5_max', 'stance hip ab/add    tau5 max [N m]', 2),
                          ('tau5_min', '                     tau5 min [N m]', 3)):
        ref = f'{paper_tau[i]:10.1f}' if paper_tau else ''
        lines.append(f'  {label} {summary[key]:10.1f} {ref}')
    lines.append('  swing joint                            |q_f| [deg]  |q(t)|avg [deg]'
                 '   paper |q_f|, avg')
    for i, label in enumerate(SWING_JOINT_LABELS):
        ref = (f'   {paper_qf[i]:5.1f} {paper_avg[i]:5.1f}' if paper_qf else '')
        lines.append(f'  {label:<38} {summary["final_error_deg"][i]:8.1f} '
                     f'{summary["mean_error_deg"][i]:12.1f} {ref}')
    lines.append(f'  mean of q6..q10                        {np.mean(summary["final_error_deg"]):8.1f} '
                 f'{np.mean(summary["mean_error_deg"]):12.1f}')
    lo, hi = summary['q4_range_deg']
    lines.append(f'  stance-hip swivel q4 range [deg]      {lo:7.1f} .. {hi:.1f}')
    contact = summary['first_ground_contact_s']
    lines.append('  swing foot below the ground: ' + (
        'never' if contact is None else
        f'from t = {contact:.2f} s, deepest {1000 * summary["max_ground_penetration_m"]:.0f} mm'))
    if summary.get('floor_contact_s') is not None:
        lines.append(f'  the floor carries the foot {1000 * summary["floor_contact_s"]:.0f} ms of '
                     f'the swing, up to {summary["floor_force_max_n"]:.0f} N')
    return '\n'.join(lines)


def format_device(report: dict) -> str:
    """How the plan fits PAM (:func:`pam_pogo_core.planner.device.device_report`)."""
    refusal = report['workspace_refusal']
    ratio = report['capability_ratio_max']
    capped = ''
    if refusal is None and report.get('speed_ceiling_axis'):
        capped = (f' (replay speed capped at {report["speed_ceiling"]:.2f} x the planned, '
                  f'{report["speed_ceiling_axis"]} over-speed limit)')
    lines = ['PAM (geometry.yaml, safety.yaml)',
             '  SetMode replay check: ' + ('passes' + capped if refusal is None
                                           else f'refused: {refusal}'),
             f'  stance-hip torques: at most {ratio:.2f} x PAM\'s capability '
             f'(t = {report["capability_ratio_max_t_s"]:.3f} s)'
             + (': within it' if ratio <= 1.0 else ': beyond it')]
    if report['lumbar_bending_max_deg'] is not None:
        lines.append(f'  lumbar lateral bending up to {report["lumbar_bending_max_deg"]:.1f} deg')
    return '\n'.join(lines)


def _stance_points(planner: Planner, t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Stance-leg points (n, 4, 3): hip, knee, ankle, toe, from the normative stance angles."""
    from pam_pogo_core.planner.model import hat_rotation
    from pam_pogo_core.planner.normative import rot_x, rot_y, rot_z
    p = planner.model.params
    legs = planner.reference.stance_leg(t)
    r_hat = hat_rotation(q[:, 3], q[:, 4])
    r_thigh = r_hat @ rot_x(legs[:, 0]) @ rot_y(legs[:, 1]) @ rot_z(legs[:, 2])
    r_shank = r_thigh @ rot_z(legs[:, 3])
    r_foot = r_shank @ rot_z(legs[:, 4])
    hip = q[:, 0:3]
    knee = hip + r_thigh @ np.array([0.0, -p.l_upper_leg_m, 0.0])
    ankle = knee + r_shank @ np.array([0.0, -p.l_lower_leg_m, 0.0])
    toe = ankle + r_foot @ np.array([p.l_toe_m, -p.l_foot_m, 0.0])
    return np.stack([hip, knee, ankle, toe], axis=1)


def write_plots(planner: Planner, result: PlanResult, out: Path) -> list[Path]:
    """Gait figure (side, front, top views) and joint-trajectory figure as PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    roll = result.rollout
    ref_q = planner.reference.q(roll.t)
    ref_pts = planner.model.trajectory_points(ref_q)
    stance = _stance_points(planner, roll.t, roll.q)
    # Keep the stance foot still in the plots (the paper's constant-velocity transformation):
    # shift x by the stance ankle's mean backward speed.
    speed = -np.polyfit(roll.t, stance[:, 2, 0], 1)[0]
    shift = np.array([1.0, 0.0, 0.0]) * (speed * roll.t)[:, None]
    pts = roll.points + shift[:, None, :]
    rpts = ref_pts + shift[:, None, :]
    spts = stance + shift[:, None, :]
    leg = [1, 2, 3, 4, 5, 3]          # swing hip, knee, ankle, heel, toe, ankle
    frames = np.linspace(0, roll.t.size - 1, 6).astype(int)
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.5))
    side, front, top = axes
    for k in frames:
        side.plot(rpts[k, leg, 0], rpts[k, leg, 1], '--', color='0.55', lw=1)
        side.plot(spts[k, :, 0], spts[k, :, 1], '-', color='0.75', lw=1)
        side.plot(pts[k, leg, 0], pts[k, leg, 1], '-', color='C0', lw=1.8)
        side.plot(pts[k, [0, 6], 0], pts[k, [0, 6], 1], '-', color='C1', lw=1.2)
    side.plot(pts[:, 5, 0], pts[:, 5, 1], ':', color='C3', lw=1, label='toe path')
    side.axhline(roll.y_ground, color='k', lw=0.8)
    side.set(title='side view (x-y), swing leg', xlabel='x forward [m]', ylabel='y up [m]',
             aspect='equal')
    side.legend(loc='upper left', fontsize=8)
    k = frames[-1]
    front.plot(rpts[k, leg, 2], rpts[k, leg, 1], '--', color='0.55', lw=1, label='normative')
    front.plot(pts[k, leg, 2], pts[k, leg, 1], '-', color='C0', lw=2, label='planned')
    front.plot(pts[k, [0, 1], 2], pts[k, [0, 1], 1], '-', color='C1', lw=2, label='pelvis')
    front.plot(spts[k, :, 2], spts[k, :, 1], '-', color='0.75', lw=1.5, label='stance leg')
    front.axhline(roll.y_ground, color='k', lw=0.8)
    front.set(title='front view (z-y), final configuration', xlabel='z lateral (right) [m]',
              ylabel='y up [m]', aspect='equal')
    front.legend(loc='upper right', fontsize=8)
    for j, c in ((0, 'C2'), (1, 'C0')):
        top.plot(pts[:, j, 2], pts[:, j, 0], '-', color=c,
                 label=('stance' if j == 0 else 'swing') + ' hip')
        top.plot(rpts[:, j, 2], rpts[:, j, 0], '--', color=c, lw=0.8)
    for k in frames:
        top.plot(pts[k, [0, 1], 2], pts[k, [0, 1], 0], '-', color='C1', lw=1)
    top.set(title='top view (z-x), hip centres', xlabel='z lateral (right) [m]',
            ylabel='x forward [m]', aspect='equal')
    top.legend(loc='best', fontsize=8)
    fig.suptitle(f'case {result.case}: {planner.problems[result.case].case.name} '
                 '(solid: planned, dashed: normative)')
    fig.tight_layout()
    gait_png = out / f'case{result.case}_gait.png'
    fig.savefig(gait_png, dpi=110)
    plt.close(fig)

    names = ('q4 stance hip swivel', 'q5 stance hip lateral tilt') + SWING_JOINT_LABELS
    fig, axes = plt.subplots(3, 3, figsize=(14, 10), sharex=True)
    for i, ax in enumerate(axes.flat[:7]):
        ax.plot(roll.t, np.rad2deg(roll.q[:, 3 + i]), color='C0', label='planned')
        ax.plot(roll.t, np.rad2deg(ref_q[:, 3 + i]), '--', color='0.4', label='normative')
        ax.set(title=names[i], ylabel='deg')
    for ax, j in zip(axes.flat[7:], (3, 4)):
        ax.plot(roll.t, roll.tau[:, j], color='C3')
        ax.set(title=f'tau{j + 1} stance hip torque', ylabel='N m')
    for ax in axes[-1]:
        ax.set_xlabel('t [s]')
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(f'case {result.case}: joint trajectories')
    fig.tight_layout()
    joints_png = out / f'case{result.case}_joints.png'
    fig.savefig(joints_png, dpi=110)
    plt.close(fig)
    return [gait_png, joints_png]


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def build_parser() -> argparse.ArgumentParser:
    """The ``pam-pogo plan`` options (``pam_pogo_control.plan_replay`` adds ``--replay``)."""
    parser = argparse.ArgumentParser(prog='pam-pogo plan', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--case', type=int, choices=(1, 2, 3, 4, 5), required=True,
                        help='1: paralyzed leg, normative pelvis; 2: unimpaired leg, all joints '
                             'optimised; 3: paralyzed leg, pelvis optimised; 4: as 3 with '
                             '|q4| <= 30 deg; 5: as 3 within PAM\'s hard stops and force '
                             '(config/planner/cases.yaml)')
    parser.add_argument('--hat', choices=HATS, default=None,
                        help='HAT model: rigid (Table 2, one body) or lumbar (the discussion\'s '
                             'lumbar joint); default the case\'s')
    parser.add_argument('--ground', choices=GROUNDS, default=None,
                        help='swing-foot ground: penalty (the paper\'s eq. (13)) or contact (a '
                             'floor that carries the foot); default the case\'s')
    parser.add_argument('--out', type=Path, default=None,
                        help='output directory (default ./plan_case<N>; created if missing)')
    parser.add_argument('--max-iter', type=int, default=100,
                        help='optimiser limit: rollouts for gauss-newton, iterations for '
                             'l-bfgs-b (default 100)')
    parser.add_argument('--method', choices=METHODS, default='gauss-newton',
                        help='optimiser (default gauss-newton)')
    parser.add_argument('--samples', type=int, default=200,
                        help='samples per cycle of the exported reference (default 200)')
    parser.add_argument('--force', action='store_true',
                        help='overwrite existing output files')
    parser.add_argument('--quiet', action='store_true', help='no per-iteration progress')
    return parser


@dataclass
class PlanOutput:
    """What :func:`plan` made: the loaded planner, the solved case and the files written."""

    planner: Planner
    result: PlanResult
    summary: dict
    device: dict
    out: Path
    reference_path: Path
    files: list[Path]
    export: ExportReport          # how the reference was cut from the rollout (midline, mean)


def output_files(args: argparse.Namespace) -> tuple[Path, list[Path]]:
    """The output folder and the four files a case writes there."""
    out = args.out if args.out is not None else Path(f'plan_case{args.case}')
    return out, [out / f'case{args.case}_{s}' for s in ('gait.png', 'joints.png',
                                                      'results.json', 'reference.npz')]


def plan(args: argparse.Namespace) -> PlanOutput:
    """Solve the case, print Table 5 and the device report, write the plots, JSON and reference.

    Raises:
        PamPogoError: a planner or configuration error; FileExistsError: an output file exists
        (without ``--force``); OSError: the folder cannot be written.
    """
    out, files = output_files(args)
    out.mkdir(parents=True, exist_ok=True)
    existing = [str(f) for f in files if f.exists()]
    if existing and not args.force:
        raise FileExistsError(f'refusing to overwrite {", ".join(existing)} (use --force or '
                              'another --out)')
    planner = Planner.load(args.hat, args.ground)
    progress = (lambda _line: None) if args.quiet else (lambda line: print(line, flush=True))
    result, summary = run_case(planner, args.case, max_iter=args.max_iter,
                               method=args.method, progress=progress)
    print(format_table5(args.case, summary))
    problem = planner.problems[args.case]
    device = device_report(result.rollout, planner.reference, problem.model, load_geometry(),
                           samples=args.samples)
    print(format_device(device))
    pngs = write_plots(planner, result, out)
    ref_path, report = export_reference(result.rollout, planner.reference, planner.model,
                                        files[3], samples=args.samples, overwrite=args.force)
    doc = {'case': args.case, 'name': problem.case.name, 'hat': problem.case.hat,
           'ground': problem.case.ground,
           'method': args.method, 'iterations': result.iterations,
           'rollouts': result.evaluations, 'wall_s': result.wall_s,
           'converged': result.converged, 'message': result.message,
           'cost': vars(result.rollout.terms), 'initial_cost': vars(result.initial_terms),
           'table5': summary, 'reference_file': str(ref_path),
           'reference_period_s': report.period_s,
           'reference_heel_strike_phase': report.heel_strike_phase,
           'pogo_samples_limited_to_orthosis_range': report.limited_samples,
           'device': device,
           'normative_source': planner.reference.gait.source}
    files[2].write_text(json.dumps(_jsonable(doc), indent=2) + '\n', encoding='utf-8')
    for f in (*pngs, files[2], ref_path):
        print(f'wrote {f}')
    print(f'replay it: /replay/load_reference with path {ref_path.resolve()} '
          f'(period {report.period_s:.3f} s)')
    return PlanOutput(planner, result, summary, device, out, ref_path,
                      [*pngs, files[2], ref_path], report)


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse bad option values before anything is solved (``parser.error`` exits 2)."""
    if args.max_iter < 1:
        parser.error('--max-iter must be >= 1')
    if args.samples < 40 or args.samples % 2:
        parser.error('--samples must be even and >= 40')


def main(argv: list[str] | None = None) -> int:
    """``pam-pogo plan --case N [--out DIR] [--max-iter N]``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    check_args(parser, args)
    try:
        plan(args)
    except (PamPogoError, OSError) as exc:
        print(f'pam-pogo plan: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
