"""Bag tools of the ``pam-pogo`` CLI: play, analyze, recover, bag-info.

* ``pam-pogo play BAG [--rate R] [--topics T ...] [--loop]``: publishes a recorded bag back onto
  its topics, serialized (rclpy publishers take the CDR bytes as they are), with the recorded
  timing scaled by ``--rate``, and with ``/clock`` (the recorded one, or generated from the bag
  time) so sim-time nodes and viewers can run against recorded data.
* ``pam-pogo analyze BAG... [--out DIR]``: the paper's measures (Figs. 3-8) into a report folder.
* ``pam-pogo recover BAG``: rebuild a readable bag from what a killed recorder left on disk.
* ``pam-pogo bag-info BAG``: like ``ros2 bag info``, plus the session metadata.

Each ``*_main(argv)`` returns the process exit status: 0 on success, 2 for bad input (the message
says what is wrong), 130 when interrupted.
"""
from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path
from typing import Any

from pam_pogo_common.stop_signals import StopSignals, checkpoint, pause
from pam_pogo_control.progress import analyze_bar
from pam_pogo_core import analysis, bag
from pam_pogo_core import topics as names
from pam_pogo_core.errors import AnalysisError, BagError
from pam_pogo_core.timing import set_stamp_ns


def _err(prog: str, msg: str) -> int:
    print(f'{prog}: {msg}', file=sys.stderr, flush=True)
    return 2


# --------------------------------------------------------------------------------------------
# play
# --------------------------------------------------------------------------------------------
def _publisher_qos(offered: tuple[bag.QosProfile, ...], depth: int) -> Any:
    """Offer what the recorded publishers offered (all reliable / all latched, or less)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliable = not offered or all(p.reliability == 'reliable' for p in offered)
    latched = bool(offered) and all(p.durability == 'transient_local' for p in offered)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST,
                      depth=max([depth] + [p.depth for p in offered]),
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


def _msg_class(type_name: str) -> Any:
    pkg, kind, name = bag.normalize_type_name(type_name).split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def _sleep_until(deadline: float) -> None:
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        pause(min(left, 0.05))


def play(path: Path | str, *, rate: float = 1.0, topics: list[str] | None = None,
         loop: bool = False, clock_hz: float | None = None, delay_s: float = 1.0,
         domain_id: int | None = None, queue_depth: int = 100,
         log: Any = print) -> dict[str, int]:
    """Publish a bag back with its recorded timing scaled by ``rate``; returns counts per topic.

    /clock: the bag's recorded /clock is replayed when present (it is the plant's clock);
    otherwise, or when ``clock_hz`` is given, /clock is generated at ``clock_hz`` (100 Hz
    default) from the bag's log time.

    Raises:
        BagError: unreadable bag, unknown topic, type not installed, bad rate.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rosgraph_msgs.msg import Clock

    if not rate > 0:
        raise BagError(f'rate must be positive, got {rate}')
    if clock_hz is not None and not clock_hz > 0:
        raise BagError(f'clock rate must be positive, got {clock_hz}')
    reader = bag.BagReader(path)
    selected = list(reader.topics) if not topics else topics
    unknown = [t for t in selected if t not in reader.topics]
    if unknown:
        raise BagError(f'{path}: no topic {unknown[0]} in the bag (has {sorted(reader.topics)})')
    generate_clock = clock_hz is not None or names.CLOCK not in reader.topics
    if generate_clock:
        selected = [t for t in selected if t != names.CLOCK]
    classes = {}
    for t in selected:
        try:
            classes[t] = _msg_class(reader.topics[t].info.type)
        except (ImportError, AttributeError) as exc:
            raise BagError(f'{t}: type {reader.topics[t].info.type} is not installed here '
                           f'({exc})') from exc
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node('pam_pogo_player', context=context)
    counts = {t: 0 for t in selected}
    try:
        pubs = {t: node.create_publisher(classes[t], t,
                                         _publisher_qos(reader.topics[t].info.offered_qos,
                                                        queue_depth))
                for t in selected}
        clock_pub = node.create_publisher(Clock, names.CLOCK, QoSProfile(depth=10)) \
            if generate_clock else None
        period = 1.0 / (clock_hz or 100.0)
        clock_msg = Clock()
        log(f'playing {path}: {len(selected)} topics, {reader.message_count} messages, '
            f'rate {rate:g}{", generated /clock" if generate_clock else ""}')
        pause(max(0.0, delay_s))                # let subscribers discover the publishers
        while True:
            t0_bag = reader.start_ns
            t0_wall = time.monotonic()
            next_clock = t0_wall
            for m in reader.messages(topics=selected):
                checkpoint()                        # Ctrl-C, when no message waits
                target = t0_wall + (m.log_time_ns - t0_bag) * 1e-9 / rate
                if clock_pub is not None:
                    while next_clock <= target:
                        _sleep_until(next_clock)
                        bag_ns = t0_bag + int((next_clock - t0_wall) * rate * 1e9)
                        set_stamp_ns(clock_msg.clock, bag_ns)
                        clock_pub.publish(clock_msg)
                        next_clock += period
                _sleep_until(target)
                pubs[m.topic].publish(m.data)       # serialized: rclpy publishes the bytes
                counts[m.topic] += 1
            if not loop or not context.ok():
                break
        # Reliable subscribers get the last samples too: the writers must outlive their ack.
        from rclpy.duration import Duration
        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=5.0))
        return counts
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def play_main(argv: list[str]) -> int:
    """``pam-pogo play BAG``: publish a bag back with its timing and /clock."""
    ap = argparse.ArgumentParser(prog='pam-pogo play', description=play_main.__doc__)
    ap.add_argument('bag', help='bag directory (or .mcap file)')
    ap.add_argument('--rate', type=float, default=1.0,
                    help='playback speed factor (2: twice as fast); default 1')
    ap.add_argument('--topics', nargs='+', default=None, help='play only these topics')
    ap.add_argument('--loop', action='store_true', help='start over at the end')
    ap.add_argument('--clock-hz', type=float, default=None,
                    help='generate /clock at this rate instead of replaying the recorded one')
    ap.add_argument('--delay', type=float, default=1.0,
                    help='seconds to wait for subscribers before the first message')
    ap.add_argument('--domain-id', type=int, default=None, help='ROS_DOMAIN_ID')
    args = ap.parse_args(argv)
    try:
        with StopSignals():     # Ctrl-C taken between messages, never inside a publish
            counts = play(args.bag, rate=args.rate, topics=args.topics, loop=args.loop,
                          clock_hz=args.clock_hz, delay_s=args.delay, domain_id=args.domain_id)
    except BagError as exc:
        return _err('pam-pogo play', str(exc))
    except KeyboardInterrupt:
        return 130
    print(f'played {sum(counts.values())} messages on {len(counts)} topics', flush=True)
    return 0


# --------------------------------------------------------------------------------------------
# analyze, recover, bag-info
# --------------------------------------------------------------------------------------------
def analyze_main(argv: list[str]) -> int:
    """``pam-pogo analyze BAG...``: the paper's measures into a report folder."""
    ap = argparse.ArgumentParser(prog='pam-pogo analyze', description=analyze_main.__doc__)
    ap.add_argument('bags', nargs='+', help='session bag directories (one or more subjects)')
    ap.add_argument('--out', default=None,
                    help='report folder (default: <bag>_report, or report_<time> for several)')
    ap.add_argument('--measures', nargs='+', choices=sorted(analysis.MEASURES), default=None,
                    help='compute only these (default: all the bags allow)')
    ap.add_argument('--base-condition', default='B',
                    help='condition whose mean amplitude is unit gain (Fig. 7); default B')
    ap.add_argument('--work-force', choices=analysis.WORK_FORCES, default='belt',
                    help='force in the work of Fig. 8: belt = measured pressures minus the '
                         'modelled seal friction (default), pressure = pressures alone (the paper)')
    ap.add_argument('--geometry', default=None, help='geometry file (default geometry.yaml)')
    ap.add_argument('--overwrite', action='store_true', help='write into a non-empty folder')
    ap.add_argument('--no-plots', action='store_true', help='numbers only')
    ap.add_argument('--quiet', action='store_true', help='no progress bar')
    args = ap.parse_args(argv)
    if args.out:
        out = Path(args.out)
    elif len(args.bags) == 1:
        b = Path(args.bags[0]).resolve()
        out = b.with_name(b.name + '_report')
    else:
        out = Path(f'report_{time.strftime("%Y%m%d_%H%M%S")}')
    try:
        from pam_pogo_core.geometry import load_geometry
        geom = load_geometry(args.geometry) if args.geometry else None
        opts = analysis.AnalysisOptions(base_condition=args.base_condition,
                                        work_force=args.work_force)
        report = analysis.analyze(args.bags, out, measures=args.measures, geometry=geom,
                                  options=opts, progress=None if args.quiet else analyze_bar(),
                                  overwrite=args.overwrite, plots=not args.no_plots)
    except (AnalysisError, BagError) as exc:
        return _err('pam-pogo analyze', str(exc))
    except Exception as exc:  # noqa: BLE001 - ConfigError and friends carry the reason
        if type(exc).__module__.startswith('pam_pogo_core'):
            return _err('pam-pogo analyze', str(exc))
        raise
    print(analysis.format_summary(report))
    print(f'report: {out} ({len(report["files"])} files)', flush=True)
    return 0


def _one_bag(prog: str, doc: str | None, what: str, argv: list[str]) -> str:
    """The BAG argument of a one-bag command."""
    ap = argparse.ArgumentParser(prog=prog, description=doc)
    ap.add_argument('bag', help=what)
    return ap.parse_args(argv).bag


def recover_main(argv: list[str]) -> int:
    """``pam-pogo recover BAG``: rebuild a readable bag from what is on disk."""
    path = _one_bag('pam-pogo recover', recover_main.__doc__, 'bag directory', argv)
    try:
        report = bag.recover(path)
    except BagError as exc:
        return _err('pam-pogo recover', str(exc))
    print(report.summary())
    print('recovered' if report.changed else 'intact: nothing to do', flush=True)
    return 0


def info_main(argv: list[str]) -> int:
    """``pam-pogo bag-info BAG``: summary of a bag, like ``ros2 bag info``."""
    path = _one_bag('pam-pogo bag-info', info_main.__doc__, 'bag directory (or .mcap file)', argv)
    try:
        print(bag.format_info(bag.BagReader(path)), flush=True)
    except BagError as exc:
        return _err('pam-pogo bag-info', str(exc))
    return 0
