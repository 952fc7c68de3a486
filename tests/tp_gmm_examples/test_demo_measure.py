"""The demo measures the messages published during a step, not a backlog from before it."""
from __future__ import annotations

import numpy as np

from tp_gmm_examples.demo_pipeline import measured_rows


def test_rows_published_before_the_measurement_are_dropped_and_commands_timed():
    # A starved operator takes queued tool poses of before a reset after it began measuring
    # (seen at load 4+: the first 0.8 s of two reproductions were the previous end pose).
    tool = [(9.0, 100.0, 0.55, -0.1, 0.24), (9.5, 100.5, 0.55, -0.1, 0.24),   # before start
            (10.0, 101.0, 0.40, 0.0, 0.40), (10.5, 101.5, 0.41, 0.0, 0.39),
            (11.0, 102.0, 0.42, 0.0, 0.38)]
    commands = [(9.6, 0.5, 0.0, 0.3), (10.25, 0.40, 0.0, 0.40), (10.75, 0.41, 0.0, 0.39)]
    samples, cmds = measured_rows(tool, commands, start=9.8)
    np.testing.assert_array_equal(samples, [[101.0, 0.40, 0.0, 0.40], [101.5, 0.41, 0.0, 0.39],
                                            [102.0, 0.42, 0.0, 0.38]])
    # Commands: only those published after the start, on the driver's clock (wall -> stamp).
    np.testing.assert_allclose(cmds, [[101.25, 0.40, 0.0, 0.40], [101.75, 0.41, 0.0, 0.39]])


def test_nothing_recorded_gives_empty_arrays():
    samples, cmds = measured_rows([], [], start=0.0)
    assert samples.shape == (0, 4) and cmds.shape == (0, 4)
