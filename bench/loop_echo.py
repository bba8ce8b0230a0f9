"""Stand-ins for the kinematics and controller processes that compute nothing (bench_control.py).

``python bench/loop_echo.py kinematics`` answers every ``/pam/cylinder_states`` sample with a
``/pam/kinematic_state`` of the same step (its arrays copied, nothing solved);
``python bench/loop_echo.py controller`` answers every kinematic state with ``/pam/valve_commands``
(constant openings). Same topics, message types, QoS and executor as the real nodes, so the
latency through them is what rclpy, DDS and this machine's scheduler cost on their own: the floor
under ``loop.latency_*`` that no node code can go below.
"""
from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node

from pam_pogo_common import qos
from pam_pogo_common.node_main import run_node
from pam_pogo_core import topics
from pam_pogo_msgs.msg import CylinderStates, KinematicState, ValveCommands


class _Echo(Node):
    """Answers each message of ``in_topic`` with its preallocated ``out`` message, stamped and
    numbered as the input (``fill`` copies the rest)."""

    def __init__(self, name: str, in_type, in_topic: str, out, out_topic: str, fill=None) -> None:
        super().__init__(name)
        self._out = out
        self._fill = fill
        self._pub = self.create_publisher(type(out), out_topic, qos.LOOP)
        self.create_subscription(in_type, in_topic, self._on, qos.LOOP)

    def _on(self, msg) -> None:
        out = self._out
        out.header.stamp = msg.header.stamp
        out.step = msg.step
        if self._fill is not None:
            self._fill(msg, out)
        self._pub.publish(out)


def _kinematic_state(msg: CylinderStates, out: KinematicState) -> None:
    out.cylinder_length_m = msg.length_m
    out.pressure_a_pa = msg.pressure_a_pa
    out.pressure_b_pa = msg.pressure_b_pa
    out.valid = True


def kinematics_echo() -> _Echo:
    return _Echo('kinematics', CylinderStates, topics.CYLINDER_STATES, KinematicState(),
                 topics.KINEMATIC_STATE, _kinematic_state)


def controller_echo() -> _Echo:
    out = ValveCommands()
    out.valve_a = np.full(10, 0.1)
    out.valve_b = np.full(10, -0.1)
    return _Echo('controller', KinematicState, topics.KINEMATIC_STATE, out,
                 topics.VALVE_COMMANDS)


def main() -> int:
    roles = {'kinematics': kinematics_echo, 'controller': controller_echo}
    if len(sys.argv) < 2 or sys.argv[1] not in roles:
        print(f'usage: {sys.argv[0]} {{{",".join(roles)}}} [--ros-args ...]', file=sys.stderr)
        return 2
    return run_node(roles[sys.argv[1]])


if __name__ == '__main__':
    raise SystemExit(main())
