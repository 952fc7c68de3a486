"""Frame-to-products latency of the reproducer (a benchmark: prints figures, asserts nothing).

Starts a ``reproducer`` process on its own DDS domain with a TP-GMM trained on synthetic
demonstrations, publishes dough poses that move a little every time (so every pose must
produce new Eq. 5 products), and measures, on the receiving side, the time from a pose's
stamp to the arrival of the products computed for it (``/tp_gmm/products`` carries that
stamp in ``data[0]``). Also reports how many poses were served (with a depth-1 subscription
the reproducer skips stale poses instead of building a backlog) and whether the last
products match the last pose.

    python -m tp_gmm_nodes.bench_reproducer --rate 1000 --seconds 30
"""
from __future__ import annotations

import argparse
import os
import random
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

__all__ = ['main']


def _train_model(path: Path) -> None:
    from tp_gmm_core import TPGMM
    from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo
    rng = np.random.default_rng(0)
    doughs = [Dough(0.55, -0.12, 0.3), Dough(0.65, 0.10, -0.5), Dough(0.50, 0.15, 1.0), Dough(0.70, -0.05, 0.0)]
    X, A, b, lengths = dataset_from_demos([dough_rolling_demo(d, rng=rng, rate=25) for d in doughs])
    TPGMM(6).fit(X, A, b, lengths=lengths).save(path, training={'t_max': 8.0})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--rate', type=float, default=100.0, help='dough poses per second (default 100)')
    parser.add_argument('--seconds', type=float, default=10.0, help='length of the run (default 10)')
    parser.add_argument('--domain', type=int, default=None, help='ROS_DOMAIN_ID (default: random 150-199)')
    args = parser.parse_args(argv)

    domain = args.domain if args.domain is not None else random.randint(150, 199)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray, String

    from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
    from tp_gmm_core.tasks import Dough, task_frames
    from tp_gmm_core import TPGMM
    from .launching import ProcessGroup, node_command, ros_environment
    from .messages import arrays_to_pose, decode_products

    work = Path(tempfile.mkdtemp(prefix='bench_reproducer_'))
    model_path = work / 'model.npz'
    _train_model(model_path)
    model = TPGMM.load(model_path)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

    with ProcessGroup(ros_environment(domain, log_dir=work / 'ros_log'), work / 'logs') as group:
        proc = group.start('reproducer', node_command('tp_gmm_nodes.reproducer', params={'model_path': str(model_path)}))
        rclpy.init(domain_id=domain)
        node = rclpy.create_node('bench_reproducer')
        latencies: list[float] = []
        last = {'msg': None}
        lock = threading.Lock()

        def on_products(msg: Float64MultiArray) -> None:
            now = node.get_clock().now().nanoseconds * 1e-9
            with lock:
                latencies.append(now - msg.data[0])
                last['msg'] = msg

        status: list[str] = []
        node.create_subscription(Float64MultiArray, '/tp_gmm/products', on_products,
                                 QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        node.create_subscription(String, '/reproducer/status', lambda m: status.append(m.data), latched)
        pub = node.create_publisher(PoseStamped, '/dough/pose', 10)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        deadline = time.monotonic() + 30
        while not any('model loaded' in s for s in status) and time.monotonic() < deadline:
            time.sleep(0.05)
        if not status:
            print('reproducer did not start:\n' + proc.output(), file=sys.stderr)
            return 1
        # Warm-up pose, then the measured stream.
        pub.publish(arrays_to_pose([0.6, 0.0, 0.02], rotation_to_quaternion(yaw_rotation(0.0)), 'wam_base',
                                   node.get_clock().now().to_msg()))
        time.sleep(1.0)
        with lock:
            latencies.clear()
        n = int(args.rate * args.seconds)
        period = 1.0 / args.rate
        start = time.monotonic()
        last_pose = None
        for i in range(n):
            # 2 mm and 0.6 deg per pose: every pose is beyond the reproducer's thresholds.
            x = 0.5 + 0.002 * (i % 100)
            yaw = -0.3 + 0.01 * (i % 60)
            last_pose = (x, yaw)
            pub.publish(arrays_to_pose([x, 0.0, 0.02], rotation_to_quaternion(yaw_rotation(yaw)), 'wam_base',
                                       node.get_clock().now().to_msg()))
            target = start + (i + 1) * period
            delay = target - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        sent_for = time.monotonic() - start
        time.sleep(1.0)
        with lock:
            lat = np.array(latencies) * 1e3
            final = decode_products(last['msg']) if last['msg'] is not None else None
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        alive = proc.running

    print(f'reproducer frame-to-products latency ({args.rate:.0f} poses/s for {args.seconds:.0f} s, '
          f'sent in {sent_for:.1f} s)')
    if lat.size:
        print(f'  products received  {lat.size} for {n} poses ({100 * lat.size / n:.1f} %; the rest '
              'were superseded by newer poses before being processed)')
        print(f'  latency p50 {np.percentile(lat, 50):.2f} ms   p99 {np.percentile(lat, 99):.2f} ms   '
              f'max {lat.max():.2f} ms')
        tail = lat[-max(1, lat.size // 10):]
        print(f'  last 10 % of the run: p50 {np.percentile(tail, 50):.2f} ms (no growing backlog if close to the start)')
    if final is not None and last_pose is not None:
        A, b = task_frames(Dough(last_pose[0], 0.0, last_pose[1]), 1)
        err = float(np.abs(final.means - model.product(A[0], b[0]).means).max())
        print(f'  last products vs. the last pose: max |mean difference| = {err:.2e} m')
    print(f'  reproducer still running: {alive}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
