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


class KinematicsEcho(Node):
    def __init__(self) -> None:
        super().__init__('kinematics')
        self._out = KinematicState()
        self._pub = self.create_publisher(KinematicState, topics.KINEMATIC_STATE, qos.LOOP)
        self.create_subscription(CylinderStates, topics.CYLINDER_STATES, self._on, qos.LOOP)

    def _on(self, msg: CylinderStates) -> None:
        out = self._out
        out.header.stamp = msg.header.stamp
        out.step = msg.step
        out.cylinder_length_m = msg.length_m
        out.pressure_a_pa = msg.pressure_a_pa
        out.pressure_b_pa = msg.pressure_b_pa
        out.valid = True
        self._pub.publish(out)


class ControllerEcho(Node):
    def __init__(self) -> None:
        super().__init__('controller')
        self._out = ValveCommands()
        self._out.valve_a = np.full(10, 0.1)
        self._out.valve_b = np.full(10, -0.1)
        self._pub = self.create_publisher(ValveCommands, topics.VALVE_COMMANDS, qos.LOOP)
        self.create_subscription(KinematicState, topics.KINEMATIC_STATE, self._on, qos.LOOP)

    def _on(self, msg: KinematicState) -> None:
        out = self._out
        out.header.stamp = msg.header.stamp
        out.step = msg.step
        self._pub.publish(out)


def main() -> int:
    roles = {'kinematics': KinematicsEcho, 'controller': ControllerEcho}
    if len(sys.argv) < 2 or sys.argv[1] not in roles:
        print(f'usage: {sys.argv[0]} {{{",".join(roles)}}} [--ros-args ...]', file=sys.stderr)
        return 2
    return run_node(roles[sys.argv[1]])


if __name__ == '__main__':
    raise SystemExit(main())
