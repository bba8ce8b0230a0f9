"""Stop signals in the tools that drive the graph (pam_pogo_common.stop_signals): recorded when
they arrive, raised at the main thread's next wait, once."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

import pytest
from pam_pogo_msgs.msg import Footswitches, GaitPhase
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

from pam_pogo_common.client import BackgroundNode
from pam_pogo_common.stop_signals import StopSignals, pause
from pam_pogo_core import bag


def test_a_signal_is_recorded_and_raised_at_the_next_pause_once():
    before = signal.getsignal(signal.SIGINT)
    with StopSignals() as stop:
        signal.raise_signal(signal.SIGINT)      # its handler runs here: no exception
        assert stop.received == 'SIGINT'
        with pytest.raises(KeyboardInterrupt):
            pause(0.0)
        # Pressed again while the session vents and stops: recorded, never raised.
        signal.raise_signal(signal.SIGTERM)
        pause(0.0)
        assert stop.received == 'SIGINT' and stop.raised
    assert signal.getsignal(signal.SIGINT) is before


def test_only_the_main_thread_raises_and_contexts_do_not_nest():
    raised = []

    def worker() -> None:
        try:
            pause(0.0)
        except KeyboardInterrupt:
            raised.append(True)
    with StopSignals() as stop:
        signal.raise_signal(signal.SIGTERM)
        t = threading.Thread(target=worker)
        t.start()
        t.join()
        assert raised == [] and stop.received == 'SIGTERM' and not stop.raised
        with pytest.raises(RuntimeError, match='already active'):
            StopSignals().__enter__()
    pause(0.0)                                  # outside: a plain sleep


@pytest.mark.graph
def test_a_signal_from_another_process_mid_take_comes_out_of_pause(domain_id):
    """SIGINT sent by another process (a terminal's Ctrl-C) at random moments while the main
    thread takes and publishes samples: every one comes out as KeyboardInterrupt from
    :func:`pause`. The handler that raised at once (before) came out of rclpy's take as
    ``RuntimeError: Unable to convert call argument '0'`` in 158 of 500 tries here."""
    rng = random.Random(7)
    where: dict[str, int] = {}
    with BackgroundNode('stop_signals_take', domain_id=domain_id) as bg:
        latest = bg.latest(GaitPhase, '/stop_signals/phase', QoSProfile(depth=50))
        pub = bg.node.create_publisher(GaitPhase, '/stop_signals/phase', QoSProfile(depth=50))
        bg.wait_for(lambda: latest.get_publisher_count() > 0, 10.0, 'the writer matched')
        msg = GaitPhase()
        for _ in range(60):
            with StopSignals():
                kicker = subprocess.Popen(
                    ['sh', '-c', f'sleep {rng.uniform(0.0, 0.01):.4f}; kill -INT {os.getpid()}'])
                try:
                    while True:
                        for _ in range(50):
                            pub.publish(msg)
                        pause(0.001)
                        latest.poll()
                except KeyboardInterrupt as exc:
                    frame = traceback.extract_tb(exc.__traceback__)[-1]
                    key = f'{os.path.basename(frame.filename)}:{frame.name}'
                    where[key] = where.get(key, 0) + 1
                finally:
                    kicker.wait(10)
    assert where == {'stop_signals.py:raise_if_requested': 60}, where


@pytest.mark.graph
def test_ctrl_c_stops_a_bag_played_faster_than_it_can_be(tmp_path, domain_id):
    """``pam-pogo play --loop`` at a rate no sleep is left at: Ctrl-C still ends it, status 130,
    no traceback (taken between two messages)."""
    lib = bag.InterfaceLibrary.from_environment()
    src = tmp_path / 'bag'
    with bag.BagWriter(src) as w:
        w.add_topic(lib.topic('/fast/footswitches', 'pam_pogo_msgs/msg/Footswitches',
                              [bag.QosProfile()]))
        for k in range(2000):
            w.write('/fast/footswitches', serialize_message(Footswitches(step=k)),
                    1_000_000_000 + k * 2_000_000)
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen(
        [str(root / 'pam-pogo'), 'play', str(src), '--loop', '--rate', '1e6', '--clock-hz',
         '1e6', '--delay', '0', '--domain-id', str(domain_id)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        line = proc.stdout.readline()
        assert 'playing' in line, line + proc.stdout.read() if proc.poll() is not None else line
        time.sleep(1.0)
        assert proc.poll() is None
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    print(out, file=sys.stderr)
    assert proc.returncode == 130 and 'Traceback' not in out, out
