"""pam-pogo: the workcell's command-line tool.

Subcommands:
  up        start the node graph (one process per node) from config/graph.yaml
  demo      what `make demo` runs
  mode      switch backdrive / teach / replay (client of /replay/set_mode)
  protocol  run the six-condition session protocol of Table IV on a simulated subject
  analyze   analyse session bags (report folder with JSON/CSV and PNG plots)
  play      publish a recorded bag back onto its topics with /clock
  recover   rebuild a readable bag from what a killed recorder left on disk
  bag-info  summary of a bag, like `ros2 bag info`
  plan      the offline dynamic motion planner (pelvic motion for a paralyzed leg)
  sweep     the protocol on a population x a grid of settings, in process (pool or Ray)
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys
import time
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pam_pogo_common.stop_signals import StopSignals

# subcommand -> (module, function, one-line help); modules are imported only when used, so
# `pam-pogo up` starts fast and a broken optional piece does not break the others.
_DELEGATED = {
    'mode': ('pam_pogo_control.mode_cli', 'main', 'switch the workcell mode'),
    'protocol': ('pam_pogo_control.protocol', 'main', 'run the Table IV session protocol'),
    'analyze': ('pam_pogo_control.bag_cli', 'analyze_main', 'analyse session bags'),
    'play': ('pam_pogo_control.bag_cli', 'play_main', 'play a bag back with /clock'),
    'recover': ('pam_pogo_control.bag_cli', 'recover_main', 'recover a bag of a killed recorder'),
    'bag-info': ('pam_pogo_control.bag_cli', 'info_main', 'summarize a bag'),
    'plan': ('pam_pogo_control.plan_replay', 'main', 'offline dynamic motion planner (--replay: on the workcell)'),
    'sweep': ('pam_pogo_control.sweep', 'main', 'population x settings sweep, in process'),
}


def _default_domain() -> int | None:
    env = os.environ.get('ROS_DOMAIN_ID')
    return int(env) if env else None


def up_main(argv: list[str]) -> int:
    """``pam-pogo up``: start the graph, bring it up (lifecycle), watch it, stop it cleanly
    on Ctrl-C or SIGTERM."""
    from pam_pogo_common.launcher import load_graph
    from pam_pogo_common.stop_signals import StopSignals
    from pam_pogo_core.errors import ConfigError

    ap = argparse.ArgumentParser(prog='pam-pogo up', description=up_main.__doc__)
    ap.add_argument('--graph', default='graph.yaml',
                    help='graph description (file in config/ or a path); default graph.yaml')
    ap.add_argument('--only', default=None,
                    help='comma-separated node names to start (default: all in the graph)')
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument('--lockstep', action='store_const', const='lockstep', dest='time_mode',
                      help='plant steps when the command arrives and publishes /clock')
    mode.add_argument('--realtime', action='store_const', const='realtime', dest='time_mode',
                      help='plant steps on the wall clock at 500 Hz')
    ap.add_argument('--domain-id', type=int, default=None,
                    help='ROS_DOMAIN_ID (default: the graph file\'s ros_domain_id)')
    ap.add_argument('--network', action='store_true',
                    help='open discovery to the subnet (default: this host only)')
    ap.add_argument('--log-dir', default=None,
                    help='write each node\'s output to DIR/<node>.log (default: print it)')
    ap.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE',
                    help='override a node parameter, e.g. plant.subject_file=subjects/SCI2.yaml')
    ap.add_argument('--timeout', type=float, default=60.0, metavar='S',
                    help='longest wait for each bring-up stage (process start, configure, '
                         'activate, the ready barrier) [s]; default %(default)s')
    args = ap.parse_args(argv)
    try:
        overrides = _parse_param_overrides(args.param)
        graph = load_graph(args.graph, domain_id=args.domain_id, time_mode=args.time_mode,
                           discovery_range='SUBNET' if args.network else None,
                           only=args.only.split(',') if args.only else None,
                           params=overrides, log_dir=args.log_dir, echo=args.log_dir is None)
    except ConfigError as exc:
        print(f'pam-pogo up: {exc}', file=sys.stderr)
        return 2
    print(f'pam-pogo up: starting {", ".join(graph.nodes)} on ROS_DOMAIN_ID={graph.domain_id} '
          f'({graph.time_mode}, discovery {graph.discovery_range}); Ctrl-C stops them all',
          flush=True)
    # Ctrl-C (or SIGTERM) during the bring-up abandons it at its next wait and stops what was
    # started; once the graph runs, it ends the watch below. Never raised at an arbitrary
    # bytecode (pam_pogo_common.stop_signals), so it cannot cut the stop short either.
    with StopSignals() as stop:
        return _up_until_stopped(graph, stop, args.timeout)


def _up_until_stopped(graph: Any, stop: StopSignals, timeout_s: float) -> int:
    """Bring ``graph`` up, watch it until a stop signal or no node is left, stop it; the exit
    status."""
    from pam_pogo_common.launcher import BringUpError
    from pam_pogo_core.errors import ConfigError
    try:
        graph.start()
        ready_s = graph.bring_up(timeout_s=timeout_s)
    except ConfigError as exc:
        print(f'pam-pogo up: {exc}', file=sys.stderr)
        graph.stop()
        return 2
    except BringUpError as exc:
        print(f'pam-pogo up: bring-up failed: {exc}', file=sys.stderr, flush=True)
        codes = graph.stop()
        print('pam-pogo up: stopped (' + ', '.join(f'{n}={c}' for n, c in codes.items()) + ')',
              flush=True)
        return 1
    except KeyboardInterrupt:
        ready_s = None
        print(f'pam-pogo up: {stop.received} during the bring-up: stopping what was started',
              flush=True)
    if ready_s is not None and not stop.received:
        print(f'pam-pogo up: graph ready in {ready_s:.1f} s ({", ".join(graph.nodes)} active, '
              f'{graph.time_mode})', flush=True)
    status = 0
    while not stop.received:
        for name, rc in graph.poll():
            status = 1
            print(f'pam-pogo up: node {name} died (exit code {rc})', file=sys.stderr, flush=True)
            tail = graph.log_tail(name)
            if tail:
                print(tail, file=sys.stderr)
        if not any(graph.alive(n) for n in graph.nodes):
            print('pam-pogo up: no node left running', file=sys.stderr)
            break
        time.sleep(0.2)     # a stop signal is recorded; the watch ends at the next check
    codes = graph.stop()
    slow = graph.stop_report()
    print('pam-pogo up: stopped (' + ', '.join(f'{n}={c}' for n, c in codes.items()) + ')'
          f'; stop took {graph.stop_s:.2f} s' + (f' (slow: {slow})' if slow else ''),
          flush=True)
    if slow or any(c != 0 for c in codes.values()):
        status = status or 1
    return status


def _parse_param_overrides(items: list[str]) -> dict[str, dict[str, object]]:
    import yaml

    from pam_pogo_core.errors import ConfigError
    out: dict[str, dict[str, object]] = {}
    for item in items:
        key, sep, value = item.partition('=')
        node, dot, name = key.partition('.')
        if not sep or not dot or not node or not name:
            raise ConfigError(f'--param {item!r}: expected NODE.NAME=VALUE')
        out.setdefault(node, {})[name] = yaml.safe_load(value)
    return out


def demo_main(argv: list[str]) -> int:
    """``pam-pogo demo``: what `make demo` runs (see README)."""
    from pam_pogo_control import demo
    return demo.main(argv)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {'up': 'start the node graph', 'demo': 'what `make demo` runs'}
    commands.update({k: v[2] for k, v in _DELEGATED.items()})
    if not argv or argv[0] in ('-h', '--help'):
        print(__doc__.strip())
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == 'up':
        return up_main(rest)
    if cmd == 'demo':
        return demo_main(rest)
    if cmd in _DELEGATED:
        module, func, _ = _DELEGATED[cmd]
        try:
            fn = getattr(importlib.import_module(module), func)
        except (ImportError, AttributeError) as exc:
            print(f'pam-pogo {cmd}: not available in this build ({exc})', file=sys.stderr)
            return 2
        return int(fn(rest) or 0)
    print(f'pam-pogo: unknown command {cmd!r}; one of: {", ".join(commands)}', file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main())
