"""Helpers of the fault suite (tests/faults): models, poses, a fake driver, file-system watches.

Plain functions and small classes; every node under test is a real process (the tests use
the ``processes`` fixture), these only play the parts around it.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import hashlib
import os
import select
import struct
import time
from pathlib import Path

import numpy as np

from ros_helpers import Repeater

__all__ = ['FakeToolPoses', 'InotifyWatch', 'dough_pose', 'file_digest', 'small_model',
           'start_small_model_reproducer', 'tree_digest']


def small_model(path: Path, seed: int = 3, n_components: int = 6, duration: float = 8.0):
    """A TP-GMM of the dough task (4 synthetic demonstrations), saved at ``path``; returns the
    model."""
    from tp_gmm_core import TPGMM
    from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo
    rng = np.random.default_rng(seed)
    doughs = [
        Dough(0.55, -0.12, 0.3),
        Dough(0.65, 0.10, -0.5),
        Dough(0.50, 0.15, 1.0),
        Dough(0.70, -0.05, 0.0),
    ]
    demos = [dough_rolling_demo(d, rng=rng, duration=duration, rate=25) for d in doughs]
    X, A, b, lengths = dataset_from_demos(demos)
    model = TPGMM(n_components).fit(X, A, b, lengths=lengths)
    model.save(path, training={'t_max': duration})
    return model


def start_small_model_reproducer(processes, folder: Path, duration: float, **params):
    """:func:`small_model` saved as ``folder/model.npz`` and a ``reproducer`` process on it,
    controlling at 100 Hz movements of ``duration`` s (``params``: further parameters);
    returns the process."""
    from tp_gmm_nodes.launching import node_command
    path = Path(folder) / 'model.npz'
    small_model(path)
    return processes.start('reproducer', node_command('tp_gmm_nodes.reproducer', params={
        'model_path': str(path), 'control_rate': 100.0, 'duration': duration, **params}))


def dough_pose(x: float, y: float, yaw: float, z: float = 0.02, stamp=None,
               frame_id: str = 'wam_base'):
    """A ``/dough/pose`` message of a dough at (x, y) with its minor axis at ``yaw``."""
    from tp_gmm_core.frames import rotation_to_quaternion, yaw_rotation
    from tp_gmm_runtime.messages import arrays_to_pose
    return arrays_to_pose([x, y, z], rotation_to_quaternion(yaw_rotation(yaw)), frame_id, stamp)


def file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree_digest(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of every file under ``folder`` (a bag is a folder)."""
    folder = Path(folder)
    return {
        p.relative_to(folder).as_posix(): file_digest(p)
        for p in sorted(folder.rglob('*'))
        if p.is_file()
    }


class FakeToolPoses(Repeater):
    """Publishes ``/wam/tool_pose`` at ``rate`` Hz from the test (a driver's liveness), until
    stopped."""

    def __init__(self, client, rate: float = 100.0) -> None:
        from geometry_msgs.msg import PoseStamped

        from tp_gmm_runtime.messages import arrays_to_pose
        super().__init__(client.publisher('/wam/tool_pose', PoseStamped),
                         lambda: arrays_to_pose([0.4, 0.0, 0.4], [1.0, 0.0, 0.0, 0.0], 'wam_base'),
                         1.0 / rate)

    def wait_matched(self, timeout: float = 60.0) -> bool:
        """Wait until a subscriber is matched and has had a few poses (a node's driver check)."""
        deadline = time.monotonic() + timeout
        while self.pub.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                return False
            time.sleep(0.02)
        time.sleep(5 * self.period)
        return True


class InotifyWatch:
    """Linux inotify on one folder: wait for a file whose name matches to be created.

    Used to act on a process at a precise point of its work (e.g. the moment the trainer
    creates the temporary file of a model it is writing), without polling.
    """

    IN_CREATE = 0x00000100
    IN_MOVED_TO = 0x00000080
    IN_NONBLOCK = 0o4000
    IN_CLOEXEC = 0o2000000

    def __init__(self, folder: Path, mask: int = IN_CREATE | IN_MOVED_TO) -> None:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        self._libc = libc
        self.fd = libc.inotify_init1(self.IN_NONBLOCK | self.IN_CLOEXEC)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), 'inotify_init1 failed')
        wd = libc.inotify_add_watch(self.fd, os.fsencode(str(folder)), mask)
        if wd < 0:
            err = ctypes.get_errno()
            os.close(self.fd)
            raise OSError(err, f'inotify_add_watch failed on {folder}')

    def wait(self, predicate, timeout: float) -> str | None:
        """The first created name for which ``predicate(name)`` is true, or None after ``timeout``
        s."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            ready, _, _ = select.select([self.fd], [], [], left)
            if not ready:
                return None
            try:
                data = os.read(self.fd, 65536)
            except BlockingIOError:
                continue
            offset = 0
            while offset + 16 <= len(data):
                _wd, _mask, _cookie, length = struct.unpack_from('iIII', data, offset)
                name = (
                    data[offset + 16 : offset + 16 + length].rstrip(b'\0').decode(errors='replace')
                )
                offset += 16 + length
                if name and predicate(name):
                    return name

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> InotifyWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def served_products(model, A, b, **params):
    """The products a reproducer with ``params`` publishes for frames ``A`` (P, D, D), ``b``:
    those of its retrieval (the default 'lqt' tracks Eq. 5 with frame relevance 0.5)."""
    from tp_gmm_nodes.reproduction import ReproducerConfig, make_retriever
    return make_retriever(model, ReproducerConfig.from_mapping(params,
                                                               ignore_unknown=True)).products(A, b)
