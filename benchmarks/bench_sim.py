"""Benchmark of the simulated WAM: real-time factor with and without the camera.

``python benchmarks/bench_sim.py [--seconds 10] [--no-ros]``

Prints, for the driver core alone (controller + physics, no ROS; also the place scene's
core through a demonstration of its teacher) and for the full ``wam_sim``
node loop in this process (ROS messages built and published at every control step, nobody
subscribed), the control steps per second, the real-time factor (simulated seconds per wall
second, as fast as possible) and the camera's cost per frame; then runs the node in real-time
mode to show it keeps 500 Hz. Timings depend on the machine and its load: they are printed,
never asserted.
"""
from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence

import numpy as np

from wam_sim_bridge.pybullet_support import describe_numpy_support

__all__ = ['bench_core', 'bench_node', 'bench_place', 'main']


def bench_core(seconds: float, *, camera: bool, width: int = 640, height: int = 480,
               camera_rate: float = 15.0, control_rate: float = 500.0) -> dict[str, float]:
    """Run the driver core (hold mode) for ``seconds`` simulated seconds as fast as possible.

    Returns
    -------
    dict
        ``steps_per_s``, ``rtf``, ``frame_ms`` (mean render time, NaN without camera),
        ``frames``.
    """
    from wam_sim_bridge.scene import CameraModel
    from wam_sim_bridge.sim import SimConfig, WamSimulation
    sim = WamSimulation(SimConfig(control_rate=control_rate, camera=CameraModel(width=width,
                                                                                height=height),
                                  camera_rate=camera_rate))
    try:
        n = int(round(seconds * control_rate))
        for _ in range(50):  # warm-up
            sim.step()
        render = 0.0
        frames = 0
        t0 = time.perf_counter()
        for _ in range(n):
            res = sim.step()
            if camera and res.frame_due:
                t1 = time.perf_counter()
                sim.render()
                render += time.perf_counter() - t1
                frames += 1
        wall = time.perf_counter() - t0
    finally:
        sim.close()
    frame_ms = render / frames * 1e3 if frames else float('nan')
    return {'steps_per_s': n / wall, 'rtf': seconds / wall, 'frame_ms': frame_ms,
            'frames': float(frames)}


def bench_place(duration: float = 10.0, control_rate: float = 500.0) -> dict[str, float]:
    """The place scene's driver core running one demonstration of the simulated teacher
    (``duration`` simulated seconds: the grasp constraint, the carry, the release, the
    object's contacts) as fast as possible, no camera.

    Returns
    -------
    dict
        ``steps_per_s``, ``rtf``, ``frame_ms`` (NaN), ``frames`` (0).
    """
    from wam_sim_bridge.controller import ControllerGains
    from wam_sim_bridge.place_scene import PLACE_HOME
    from wam_sim_bridge.place_sim import PlaceSimulation
    from wam_sim_bridge.sim import SimConfig
    sim = PlaceSimulation(SimConfig(control_rate=control_rate, home=PLACE_HOME,
                                    gains=ControllerGains(rest_posture=PLACE_HOME),
                                    teach_duration=duration))
    try:
        run = sim.start_teaching()
        n = 0
        t0 = time.perf_counter()
        while not run.event.is_set():
            sim.step()
            n += 1
        wall = time.perf_counter() - t0
    finally:
        sim.close()
    return {'steps_per_s': n / wall, 'rtf': n / control_rate / wall, 'frame_ms': float('nan'),
            'frames': 0.0}


def bench_node(seconds: float, *, camera: bool, real_time: bool = False, width: int = 640,
               height: int = 480, scene: str = 'dough') -> dict[str, float]:
    """Run the ``wam_sim`` node in this process for ``seconds`` wall seconds.

    Returns
    -------
    dict
        ``steps_per_s``, ``rtf``, ``frame_ms`` (render + message + publish, NaN without camera),
        ``overruns`` (real-time mode: times the loop fell more than ``MAX_CATCH_UP_S`` behind).
    """
    import rclpy
    from rclpy.parameter import Parameter

    from wam_sim_bridge.wam_sim import WamSimNode
    context = rclpy.Context()
    rclpy.init(context=context, args=['--ros-args', '--log-level', 'warn'])
    node = None
    try:
        overrides = [Parameter('real_time', value=real_time), Parameter('camera_enabled',
                                                                        value=camera),
                     Parameter('camera_width', value=width), Parameter('camera_height',
                                                                       value=height),
                     Parameter('scene', value=scene)]
        node = WamSimNode(context=context, parameter_overrides=overrides)
        time.sleep(0.5)  # warm-up
        s0, t_sim0, f0, ms0 = (
            node.stats['steps'],
            node.sim.time,
            node.stats['frames'],
            node.stats['frame_ms'],
        )
        t0 = time.monotonic()
        time.sleep(seconds)
        wall = time.monotonic() - t0
        steps = node.stats['steps'] - s0
        frames = node.stats['frames'] - f0
        out = {'steps_per_s': steps / wall, 'rtf': (node.sim.time - t_sim0) / wall,
               'frame_ms': (node.stats['frame_ms'] - ms0) / frames if frames else float('nan'),
               'overruns': float(node.stats['overruns'])}
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return out


def _row(label: str, r: dict[str, float]) -> str:
    frame = f'{r["frame_ms"]:6.1f} ms/frame' if np.isfinite(r['frame_ms']) else '      - ms/frame'
    extra = f', {int(r["overruns"])} overruns' if 'overruns' in r else ''
    return f'  {label:<44s} {r["steps_per_s"]:8.0f} steps/s   RTF {r["rtf"]:6.2f}   {frame}{extra}'


def main(argv: Sequence[str] | None = None) -> None:
    """Print the benchmark table (see the module doc)."""
    parser = argparse.ArgumentParser(description='Real-time factor of the simulated WAM with and '
                                                 'without the camera.')
    parser.add_argument('--seconds', type=float, default=10.0,
                        help='simulated seconds (core) / wall seconds (node)')
    parser.add_argument('--no-ros', action='store_true', help='only the ROS-free driver core')
    args = parser.parse_args(argv)
    print(f'wam_sim benchmark: 500 Hz control, camera 15 Hz, {os.cpu_count()} CPUs, load '
          f'{os.getloadavg()[0]:.2f}')
    print(describe_numpy_support())   # without it, the camera rows cost ~4x
    print('driver core (controller + PyBullet, no ROS), as fast as possible:')
    print(_row('no camera', bench_core(args.seconds, camera=False)))
    print(_row('camera 640x480', bench_core(args.seconds, camera=True)))
    print(_row('camera 320x240', bench_core(args.seconds, camera=True, width=320, height=240)))
    print(_row('place scene, a teacher demonstration', bench_place(args.seconds)))
    if args.no_ros:
        return
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    print('wam_sim node loop (messages published every step), as fast as possible:')
    print(_row('no camera', bench_node(args.seconds, camera=False)))
    print(_row('camera 640x480', bench_node(args.seconds, camera=True)))
    print(_row('place scene, no camera', bench_node(args.seconds, camera=False,
                                                    scene='place')))
    print('wam_sim node loop, real time (target RTF 1.00):')
    print(_row('camera 640x480', bench_node(args.seconds, camera=True, real_time=True)))


if __name__ == '__main__':
    main()
