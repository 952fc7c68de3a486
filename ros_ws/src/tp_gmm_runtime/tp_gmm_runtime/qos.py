"""Every QoS profile of the suite's nodes, chosen once (``docs/interfaces.md`` has the table).

The simulator (``wam_sim_bridge``, a stand-in for a robot driver) defines the driver side's
profiles itself; ``tests/integration/test_interfaces.py`` checks that both sides agree.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ['COLLECT', 'COLLECT_BEST_EFFORT', 'COLLECT_LATCHED', 'LATCHED', 'LATEST', 'OBSERVER',
           'RELIABLE', 'SENSOR']


def _keep_last(depth: int, reliability: ReliabilityPolicy,
               durability: DurabilityPolicy) -> QoSProfile:
    # Every profile here keeps the last ``depth`` messages; none keeps all (an unbounded
    # queue would grow without limit behind a slow subscriber).
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


LATCHED = _keep_last(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
"""The current value of a slow-changing fact (model, products, statuses, the camera pose):
reliable and transient local, so a late or restarted node gets it at once."""

LATEST = _keep_last(1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
"""Only the newest message matters (the reproducer's dough poses and driver liveness): a
depth of 1 means a busy node skips stale messages instead of working off a backlog."""

RELIABLE = _keep_last(10, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
"""Every message counts, at a modest rate: commands and mode switches to the driver, the
detected dough poses and sizes."""

OBSERVER = _keep_last(1, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
"""A watcher off the control path (the live view) of the robot's streams and commands: best
effort (a reliable reader makes its writer keep and resend for it) and one deep (only the
newest matters to a view)."""

SENSOR = _keep_last(5, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
"""Camera images and camera info: best effort (a late image is worthless)."""

COLLECT = _keep_last(5000, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
"""An operator or a test collecting every message of a topic (e.g. the 500 Hz tool poses):
10 s of them, since the reader's history is all that is kept while the collecting process's
executor waits (with 1000, a collector starved of the GIL for 4 s kept 1995 of 3000,
``tests/faults/test_collector_starved.py``)."""

COLLECT_BEST_EFFORT = _keep_last(100, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
"""The same for best-effort topics (camera images)."""

COLLECT_LATCHED = _keep_last(1000, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
"""The same for a latched topic whose every update counts (the products in the benchmark)."""
