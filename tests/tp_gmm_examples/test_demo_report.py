"""The demo's metrics of the start and the commanded attractor, against hand-computed values."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core.tasks import Dough
from tp_gmm_examples.demo_report import Run, attractor_figures, evaluate, metrics_table


def test_start_error_and_largest_attractor_speed_by_hand():
    t = np.arange(0.0, 1.0, 0.002)                               # the robot, 500 Hz
    x = np.c_[0.5 + 0.0 * t, 0.0 * t, 0.3 + 0.0 * t]
    tc = np.arange(0.1, 1.0, 0.005)                              # commands from t = 0.1 s
    xc = np.c_[0.5 + 0.2 * (tc - 0.1), 0.0 * tc, 0.3 + 0.0 * tc]  # 0.2 m/s along x ...
    xc[0, 1] = 0.004                                             # ... the first 4 mm aside
    fast = tc >= 0.6
    xc[fast, 0] = xc[fast, 0] + 0.5 * (tc[fast] - 0.6)           # then 0.7 m/s
    start_error, speed = attractor_figures(t, x, np.c_[tc, xc])
    assert start_error == pytest.approx(0.004)
    assert speed == pytest.approx(0.7, rel=1e-9)
    _, slow = attractor_figures(t, x, np.c_[tc, xc][~fast])
    assert slow == pytest.approx(np.hypot(0.2 * 0.1, 0.004) / 0.1)   # includes the first step


def test_the_metrics_and_the_table_carry_them():
    t = np.linspace(0.0, 2.0, 201)
    x = np.c_[0.4 + 0.1 * t, 0.0 * t, 0.2 + 0.0 * t]
    commands = np.c_[t, x + [0.0, 0.0, 0.002]]
    m = evaluate(Run('far left', 'extrapolation', Dough(0.6, 0.0, 0.0), t, x, commands=commands,
                     node_speed=0.1004))
    assert m.start_error_m == pytest.approx(0.002)
    assert m.max_attractor_speed_m_s == pytest.approx(0.1)
    row = metrics_table([m]).splitlines()[-1]
    assert row.startswith('| far left | ') and '| 2.0 | 0.100 / 0.10 |' in row
