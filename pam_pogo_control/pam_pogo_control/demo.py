"""`make demo`: bring up what is built and show it working.

``pam-pogo demo --walker`` starts the simulated plant alone (robot vented: the walker walks on
its own), prints a live one-line summary from the ground truth and writes a plot of the pelvic
trajectory. The default runs the session protocol (``pam-pogo protocol``) on one subject when the
protocol runner is present.
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np


def walker_demo(*, seconds: float, subject: str, out: Path, domain_id: int | None) -> int:
    """Run the plant alone in realtime for ``seconds`` of sim time; plot the pelvis."""
    from pam_pogo_common import qos
    from pam_pogo_common.client import BackgroundNode
    from pam_pogo_common.launcher import load_graph
    from pam_pogo_core import topics
    from pam_pogo_core.geometry import TASK_AXIS_NAMES
    from pam_pogo_core.timing import stamp_s
    from pam_pogo_msgs.msg import GroundTruth

    out.mkdir(parents=True, exist_ok=True)
    graph = load_graph('graph_plant.yaml', domain_id=domain_id, log_dir=out / 'logs',
                       params={'plant': {'subject_file': subject}})
    samples: list[tuple[float, np.ndarray, float, float]] = []

    def on_truth(msg: GroundTruth) -> None:
        t = stamp_s(msg.header.stamp)
        samples.append((t, np.array(msg.position), msg.gait_phase, msg.cadence_hz))

    print(f'demo: plant only, realtime, subject {subject}, robot vented: the walker walks on its '
          f'own for {seconds:.0f} s (ROS_DOMAIN_ID={graph.domain_id})', flush=True)
    with graph, BackgroundNode('pam_pogo_demo', graph.domain_id) as client:
        client.node.create_subscription(GroundTruth, topics.GROUND_TRUTH, on_truth, qos.LOOP)
        try:
            client.wait_for(lambda: samples, 30.0, 'the plant\'s ground truth')
        except TimeoutError as exc:
            print(f'demo: {exc}\n{graph.log_tail("plant")}', file=sys.stderr)
            return 1
        t0 = samples[0][0]
        while samples[-1][0] - t0 < seconds:
            if graph.poll():
                print(f'\ndemo: the plant died:\n{graph.log_tail("plant")}', file=sys.stderr)
                return 1
            t, pos, phase, cad = samples[-1]
            print(f'\r t={t - t0:5.1f} s  phase={phase:4.2f}  cadence={cad:4.2f} Hz  '
                  f'x={pos[0]:+.3f} y={pos[1]:+.3f} z={pos[2]:+.3f} m  '
                  f'rot={np.degrees(pos[3]):+5.1f} obl={np.degrees(pos[4]):+5.1f} deg  vented',
                  end='', flush=True)
            time.sleep(0.2)
    print()
    t = np.array([s[0] for s in samples]) - t0
    pos = np.array([s[1] for s in samples])
    path = out / 'pelvis_trajectory.png'
    plot_pelvis(t, pos, TASK_AXIS_NAMES, path, title=f'{subject}: walker alone, robot vented')
    lat = pos[:, 1]
    print(f'demo: {len(samples)} samples over {t[-1]:.1f} s sim time; lateral range '
          f'{100 * (lat.max() - lat.min()):.1f} cm; plot: {path}')
    return 0


def plot_pelvis(t: np.ndarray, pos: np.ndarray, names: tuple[str, ...], path: Path, *,
                title: str) -> None:
    """Plot the five PAM axes against time (cm and degrees) into ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(5, 1, sharex=True, figsize=(8, 9))
    for i, ax in enumerate(axes):
        scale, unit = (100.0, 'cm') if i < 3 else (np.degrees(1.0), 'deg')
        ax.plot(t, scale * (pos[:, i] - pos[:, i].mean()), lw=1.0)
        ax.set_ylabel(f'{names[i]} [{unit}]')
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel('time [s]')
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog='pam-pogo demo', description=__doc__)
    ap.add_argument('--walker', action='store_true',
                    help='only the plant: the walker walking with the robot vented')
    ap.add_argument('--seconds', type=float, default=8.0, help='sim time to run (walker demo)')
    ap.add_argument('--subject', default='subjects/SCI2.yaml', help='subject file')
    ap.add_argument('--out', default='demo_output', help='output folder')
    ap.add_argument('--domain-id', type=int, default=None, help='ROS_DOMAIN_ID')
    args, rest = ap.parse_known_args(argv)
    has_protocol = importlib.util.find_spec('pam_pogo_control.protocol') is not None
    if args.walker or not has_protocol:
        from pam_pogo_common.launcher import BringUpError
        from pam_pogo_core.errors import ConfigError
        try:
            return walker_demo(seconds=args.seconds, subject=args.subject, out=Path(args.out),
                               domain_id=args.domain_id)
        except (ConfigError, BringUpError) as exc:
            print(f'pam-pogo demo: {exc}', file=sys.stderr)
            return 2
    from pam_pogo_control import protocol
    subject = Path(args.subject).stem
    session = Path(args.out) / f'{subject}_{time.strftime("%Y%m%d_%H%M%S")}'
    return protocol.main(['--subject', subject, '--out', str(session)] + rest)
