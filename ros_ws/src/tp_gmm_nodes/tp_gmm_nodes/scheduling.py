"""Real-time scheduling of a process's threads (Linux), for nodes that must answer on time.

On a machine whose cores are busy with other work, the default scheduler lets a node wait
for a core for tens of milliseconds (measured for the reproducer by ``make bench-reproducer
--load 2``, see the README). ``SCHED_FIFO`` threads run before every ordinary one. A
Python process needs it on all its threads, not only the one that asks: its executor, its
other Python threads (one of them may hold the GIL the executor waits for) and the DDS
threads the middleware started. No rclpy import: tested without ROS.
"""
from __future__ import annotations

import os
from pathlib import Path

__all__ = ['PRIORITY_RANGE', 'set_realtime_priority']

PRIORITY_RANGE = (1, 99)
"""The ``SCHED_FIFO`` priorities Linux accepts (higher runs first)."""


def set_realtime_priority(priority: int) -> int:
    """Give every thread of this process ``SCHED_FIFO`` at ``priority``; returns how many.

    Threads started later inherit the policy of the thread that starts them.

    Raises
    ------
    ValueError
        If ``priority`` is outside :data:`PRIORITY_RANGE`.
    OSError
        If the system refuses it (not permitted: the message says how to allow it), or
        on a system without ``SCHED_FIFO``.
    """
    lo, hi = PRIORITY_RANGE
    if not lo <= int(priority) <= hi:
        raise ValueError(f'a real-time priority is {lo} to {hi}, got {priority}')
    if not hasattr(os, 'sched_setscheduler'):
        raise OSError('this system has no SCHED_FIFO scheduling (Linux only)')
    param = os.sched_param(int(priority))
    threads = [int(p.name) for p in Path('/proc/self/task').iterdir()]
    done = 0
    for tid in threads:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            done += 1
        except ProcessLookupError:      # the thread ended meanwhile
            continue
        except PermissionError:
            raise OSError('not permitted: run the node as root, give it CAP_SYS_NICE, or '
                          'allow real-time priorities for the user (ulimit -r, '
                          '/etc/security/limits.conf rtprio)') from None
    return done
