"""pam-pogo mode: switch the workcell mode (the client of /replay/set_mode).

What `ros2 service call /replay/set_mode pam_pogo_msgs/srv/SetMode "{...}"` does on a full
install, with names instead of index lists. Fields not given take the service's defaults
(sync on, state estimator, PAM only, scale 1, offset 0), as with `ros2 service call`.

  pam-pogo mode backdrive
  pam-pogo mode teach [--pogo]                 record PAM (and POGO) in backdrive
  pam-pogo mode replay [--sync off] [--estimator footswitch] [--pogo]
                       [--scale y=1.2] [--scale pogo=1.3] [--offset knees=-0.01]
  pam-pogo mode replay --teach-pogo            PAM replays while the legs are taught (cond. E)
  pam-pogo mode replay --assist adaptive --gain-schedule lateral_support_in_swing
                                               assistance only as needed (pam_pogo_core.assist)
  pam-pogo mode cancel                         discard a running teach recording
  pam-pogo mode save FILE.npz | load FILE.npz  the mean trajectory, on the replay node's machine
  pam-pogo mode status                         print the latched ModeState

Axes for --scale/--offset: x y z rotation obliquity left_hip left_knee right_hip right_knee, or
the groups all, pam, pogo, hips, knees. Exit status: 0 done, 1 refused or no answer, 2 usage.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from pam_pogo_core import phase
from pam_pogo_core.geometry import TASK_AXIS_NAMES, TASK_AXIS_UNITS

GROUPS = {
    'all': TASK_AXIS_NAMES,
    'pam': TASK_AXIS_NAMES[:5],
    'pogo': TASK_AXIS_NAMES[5:],
    'hips': ('left_hip', 'right_hip'),
    'knees': ('left_knee', 'right_knee'),
}
SWITCHES = ('backdrive', 'teach', 'replay', 'cancel')


class UsageError(ValueError):
    """A command line that cannot become a request."""


def parse_axis_values(items: list[str], default: float, what: str) -> list[float]:
    """``['y=1.2', 'knees=-0.01,x=1']`` -> 9 values (later items override earlier ones)."""
    values = [float(default)] * len(TASK_AXIS_NAMES)
    for item in items:
        for part in item.split(','):
            name, sep, text = part.partition('=')
            name = name.strip()
            if not sep or not name:
                raise UsageError(f'--{what} {part!r}: expected AXIS=VALUE')
            axes = GROUPS.get(name, (name,) if name in TASK_AXIS_NAMES else None)
            if axes is None:
                raise UsageError(f'--{what}: unknown axis {name!r}; axes: '
                                 f'{" ".join(TASK_AXIS_NAMES)}; groups: {" ".join(GROUPS)}')
            try:
                v = float(text)
            except ValueError:
                raise UsageError(f'--{what} {part!r}: {text!r} is not a number') from None
            for a in axes:
                values[TASK_AXIS_NAMES.index(a)] = v
    return values


def default_domain_id() -> int:
    env = os.environ.get('ROS_DOMAIN_ID')
    if env:
        return int(env)
    from pam_pogo_core.config import load_yaml
    return int(load_yaml('graph.yaml').get('ros_domain_id', 0))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='pam-pogo mode', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('command', choices=SWITCHES + ('save', 'load', 'status'),
                    help='mode to switch to, or save / load / status')
    ap.add_argument('file', nargs='?', help='mean-trajectory file (save / load)')
    ap.add_argument('--sync', choices=('on', 'off'), default='on',
                    help='replay timing adjusted by the phase estimate (default on)')
    ap.add_argument('--estimator', choices=phase.ESTIMATORS, default='state',
                    help='phase estimator: state comparison, eq. (2) (default); the footswitch '
                    'baseline; or anchored (the phase from the walker\'s own right heel strikes, '
                    'for walkers whose body the robot moves)')
    ap.add_argument('--pogo', action='store_true',
                    help='POGO replayed (replay) or taught (teach) together with PAM')
    ap.add_argument('--teach-pogo', action='store_true',
                    help='replay PAM only while recording the legs (condition E)')
    ap.add_argument('--scale', action='append', default=[], metavar='AXIS=VALUE',
                    help='amplitude scale about the midrange, e.g. y=1.2 or pogo=1.3')
    ap.add_argument('--offset', action='append', default=[], metavar='AXIS=VALUE',
                    help='offset added to the reference [m or rad], e.g. knees=-0.01')
    ap.add_argument('--assist', choices=('fixed', 'adaptive'), default='fixed',
                    help='replay: the configured gains, or assist-as-needed per cycle')
    ap.add_argument('--gain-schedule', default='', metavar='NAME',
                    help='replay: a phase schedule of config/gain_schedules.yaml (default none)')
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else config/graph.yaml)')
    ap.add_argument('--timeout', type=float, default=10.0,
                    help='seconds to wait for the replay node (default 10)')
    return ap


def format_mode(m) -> str:
    """A ModeState message as a few readable lines."""
    ref = (f'T0 {m.reference_period_s:.3f} s, {"PAM + POGO" if m.reference_has_pogo else "PAM"}'
           if m.reference_available else 'none')
    scale = [f'{n}={v:g}' for n, v in zip(TASK_AXIS_NAMES, m.amplitude_scale) if v != 1.0]
    offset = [f'{n}={v:g} {u}' for n, v, u in zip(TASK_AXIS_NAMES, m.offset, TASK_AXIS_UNITS)
              if v != 0.0]
    return '\n'.join([
        f'mode: {m.mode}',
        f'sync: {"on" if m.sync else "off"}   estimator: {m.estimator}   '
        f'pogo: {"on" if m.pogo else "off"}',
        f'reference: {ref}',
        f'amplitude_scale: {", ".join(scale) or "1 on every axis"}',
        f'offset: {", ".join(offset) or "none"}',
        f'assist: {m.assist or "fixed"}   gain schedule: {m.gain_schedule or "constant"}',
        f'message: {m.message}',
    ])


def main(argv: list[str]) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        if args.command in ('save', 'load') and not args.file:
            raise UsageError(f'{args.command} needs a FILE')
        if args.command not in ('save', 'load') and args.file:
            raise UsageError(f'unexpected argument {args.file!r}')
        scale = parse_axis_values(args.scale, 1.0, 'scale')
        offset = parse_axis_values(args.offset, 0.0, 'offset')
        domain = args.domain_id if args.domain_id is not None else default_domain_id()
    except (UsageError, ValueError) as exc:
        ap.print_usage(sys.stderr)
        print(f'pam-pogo mode: {exc}', file=sys.stderr)
        return 2
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

    from pam_pogo_common import qos
    from pam_pogo_core import topics
    from pam_pogo_common.client import BackgroundNode
    from pam_pogo_msgs.msg import ModeState
    from pam_pogo_msgs.srv import FilePath, SetMode

    with BackgroundNode(f'pam_pogo_mode_{os.getpid()}', domain) as client:
        try:
            if args.command == 'status':
                got: list = []
                client.node.create_subscription(ModeState, topics.MODE, got.append, qos.LATCHED)
                client.wait_for(lambda: got, args.timeout, 'the latched /pam/mode')
                print(format_mode(got[-1]))
                return 0
            if args.command in ('save', 'load'):
                # The node resolves paths on its own machine and in its own working directory:
                # send an absolute path so "FILE" means the file here.
                path = str(Path(args.file).expanduser().resolve())
                name = topics.SAVE_REFERENCE if args.command == 'save' else topics.LOAD_REFERENCE
                res = client.call(FilePath, name, FilePath.Request(path=path), args.timeout)
            else:
                req = SetMode.Request()
                req.mode = args.command
                req.sync = args.sync == 'on'
                req.estimator = args.estimator
                req.pogo = args.pogo
                req.teach_pogo = args.teach_pogo
                req.amplitude_scale = scale
                req.assist = args.assist
                req.gain_schedule = args.gain_schedule
                req.offset = offset
                res = client.call(SetMode, topics.SET_MODE, req, args.timeout)
        except TimeoutError:
            print(f'pam-pogo mode: no answer from the replay node on ROS_DOMAIN_ID={domain} '
                  f'within {args.timeout:g} s (is the graph up? `pam-pogo up`)', file=sys.stderr)
            return 1
    if not res.success:
        print(f'pam-pogo mode: refused: {res.message}', file=sys.stderr)
        return 1
    print(res.message)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
