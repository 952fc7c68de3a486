"""Detection of PyBullet's numpy support (issue 15, point 5): what the camera cost depends on."""
from __future__ import annotations

import numpy as np
import pytest

from wam_sim_bridge import pybullet_support

import bench_sim


class _Logger:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, text: str) -> None:
        self.lines.append(('info', text))

    def warning(self, text: str) -> None:
        self.lines.append(('warning', text))


@pytest.mark.sim
def test_numpy_support_is_whether_the_camera_returns_numpy_arrays():
    """The detection says what getCameraImage does (arrays with numpy support, else lists)."""
    import pybullet as pb
    client = pb.connect(pb.DIRECT)
    try:
        rgb = pb.getCameraImage(8, 6, physicsClientId=client)[2]
    finally:
        pb.disconnect(client)
    assert pybullet_support.numpy_support() == isinstance(rgb, np.ndarray)


def test_the_log_line_says_it_and_warns_with_the_fix_without_numpy(monkeypatch):
    import pybullet as pb
    logger = _Logger()
    supported = pybullet_support.log_numpy_support(logger)
    assert logger.lines == [('info' if supported else 'warning',
                             pybullet_support.describe_numpy_support())]
    monkeypatch.setattr(pb, 'isNumpyEnabled', lambda: 0)   # a build without numpy
    logger = _Logger()
    assert pybullet_support.log_numpy_support(logger) is False
    level, text = logger.lines[0]
    assert level == 'warning' and 'numpy support: NO' in text and '--no-build-isolation' in text


@pytest.mark.sim
def test_bench_sim_prints_it(capsys):
    bench_sim.main(['--seconds', '0.1', '--no-ros'])
    assert pybullet_support.describe_numpy_support() in capsys.readouterr().out
