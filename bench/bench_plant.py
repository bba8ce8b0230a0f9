"""Plant benchmarks (issue 2): in-process step speed, lockstep speed over DDS, force capability.

Prints one line per figure, ``name: value unit``:

* ``plant.inprocess_speed`` (target >= 20 x real time): the plant (walker, pneumatics, MuJoCo,
  sensors) stepped in this process, no ROS, armed, with a valve pattern that keeps the
  chambers busy.
* ``plant.lockstep_speed`` (target >= 2 x real time): the plant node as its own process in
  lockstep, answered by a minimal command client (one ValveCommands per CylinderStates).
* ``plant.*_cpu*``: CPU time per step (in this process; in the plant node's process), which
  does not depend on how loaded the shared machine is, and the speed it would allow.
* ``plant.force_*``: PAM's largest pure force at 300 kPa from the geometry's Jacobian and the
  cylinder force bounds (linear program), against the paper's ~600 N horizontal / ~300 N
  vertical (section II.A.1).
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np


def inprocess_speed(seconds: float = 20.0) -> tuple[float, float]:
    from pam_pogo_sim.physics import make_plant
    plant = make_plant('subjects/SCI2.yaml', seed=0)
    plant.vented = False
    n = int(seconds / plant.dt)
    k = np.arange(10)
    warm = 500
    for i in range(warm):
        plant.step(np.sin(0.01 * i + k), np.cos(0.01 * i + k))
    t0 = time.perf_counter()
    c0 = time.process_time()
    for i in range(n):
        va = np.sin(0.01 * i + k)           # a busy pattern: every chamber fills and dumps
        plant.step(va, -va)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return n * plant.dt / wall, cpu / n * 1e6


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a process [s] (Linux /proc)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def lockstep_speed(seconds: float = 15.0) -> tuple[float, float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from pam_pogo_common import qos
    from pam_pogo_core import topics
    from pam_pogo_common.launcher import Graph, NodeSpec
    from pam_pogo_msgs.msg import CylinderStates, ValveCommands

    domain = 90 + os.getpid() % 10
    with tempfile.TemporaryDirectory() as logs:
        graph = Graph([NodeSpec('plant', 'pam_pogo_sim', 'plant',
                                params={'subject_file': 'subjects/SCI2.yaml',
                                        'lockstep_timeout_s': 1.0})],
                      domain_id=domain, time_mode='lockstep', log_dir=logs)
        with graph:
            ctx = rclpy.context.Context()
            rclpy.init(context=ctx, domain_id=domain)
            node = rclpy.create_node('bench_command_client', context=ctx)
            pub = node.create_publisher(ValveCommands, topics.VALVE_COMMANDS, qos.LOOP)
            cmd = ValveCommands()
            seen = {'first': None, 'last': None}

            def on_states(msg: CylinderStates) -> None:
                cmd.step = msg.step
                pub.publish(cmd)
                now = time.perf_counter()
                if seen['first'] is None and msg.step > 0:
                    seen['first'] = (now, int(msg.step))
                seen['last'] = (now, int(msg.step))

            node.create_subscription(CylinderStates, topics.CYLINDER_STATES, on_states, qos.LOOP)
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            deadline = time.perf_counter() + 60.0
            while seen['first'] is None and time.perf_counter() < deadline:
                executor.spin_once(timeout_sec=0.1)
            if seen['first'] is None:
                raise RuntimeError('plant node never answered: ' + graph.log_tail('plant'))
            pid = graph.procs['plant'].pid
            cpu0, k_cpu0 = _cpu_s(pid), seen['last'][1]
            t_end = time.perf_counter() + seconds
            while time.perf_counter() < t_end:
                executor.spin_once(timeout_sec=0.1)
            cpu1, k_cpu1 = _cpu_s(pid), seen['last'][1]
            (t0, k0), (t1, k1) = seen['first'], seen['last']
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return (k1 - k0) * 0.002 / (t1 - t0), (cpu1 - cpu0) / max(1, k_cpu1 - k_cpu0) * 1e6


def force_capability() -> dict[str, float]:
    from pam_pogo_core.geometry import load_geometry
    from pam_pogo_sim.physics import pam_force_capability
    geom = load_geometry()
    angles = np.linspace(0.0, 2.0 * np.pi, 72, endpoint=False)
    horizontal = np.array([pam_force_capability(geom, [np.cos(a), np.sin(a), 0.0])
                           for a in angles])
    return {
        'plant.force_horizontal_mean': horizontal.mean(),
        'plant.force_horizontal_min': horizontal.min(),
        'plant.force_horizontal_max': horizontal.max(),
        'plant.force_lateral': pam_force_capability(geom, [0.0, 1.0, 0.0]),
        'plant.force_vertical_up': pam_force_capability(geom, [0.0, 0.0, 1.0]),
        'plant.force_vertical_down': pam_force_capability(geom, [0.0, 0.0, -1.0]),
    }


def main() -> None:
    speed, cpu_us = inprocess_speed()
    print(f'plant.inprocess_speed: {speed:.1f} x_realtime', flush=True)
    # Load-independent companions: CPU time per step, and the speed that CPU time allows.
    print(f'plant.inprocess_step_cpu: {cpu_us:.1f} us', flush=True)
    print(f'plant.inprocess_speed_cpu: {2000.0 / cpu_us:.1f} x_realtime', flush=True)
    lock, lock_cpu_us = lockstep_speed()
    print(f'plant.lockstep_speed: {lock:.2f} x_realtime', flush=True)
    print(f'plant.lockstep_node_cpu_per_step: {lock_cpu_us:.0f} us', flush=True)
    for name, value in force_capability().items():
        print(f'{name}: {value:.0f} N', flush=True)
    print(f'plant.machine_load_1min: {os.getloadavg()[0]:.2f} processes', flush=True)


if __name__ == '__main__':
    main()
