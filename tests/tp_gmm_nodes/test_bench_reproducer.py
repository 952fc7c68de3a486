"""The reproducer benchmark's command line (its runs over DDS are the fault suite's)."""
from __future__ import annotations

import pytest

from tp_gmm_nodes.bench_reproducer import parse_params


def test_param_values_are_typed_as_ros_reads_them_from_the_command_line():
    # '-p visualisation_rate:=0.5' is a double for ROS: --param must pass the same type
    # (a quoted '0.5' string made the reproducer refuse to start).
    params = parse_params(['visualisation_rate=0.5', 'path_steps=20', 'orientation=model',
                           'frame_topics=["", /a, /b]', 'use_clock=wall'])
    assert params == {'visualisation_rate': 0.5, 'path_steps': 20, 'orientation': 'model',
                      'frame_topics': ['', '/a', '/b'], 'use_clock': 'wall'}


def test_a_param_without_a_value_is_refused_with_the_form_to_use():
    with pytest.raises(ValueError, match='NAME=VALUE'):
        parse_params(['visualisation_rate'])
