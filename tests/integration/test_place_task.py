"""A task of its own frames over DDS: recorded into bags, trained, reproduced, the frames moving.

The three-frame approach-and-place task, configured only by ``config/place/place_task.yaml``
(its own topic names: ``/arm/tool_pose``, ``/fixture/pose``, ``/target/pose``, commands on
``/arm/impedance_command``), through the real ``demo_recorder``, ``trainer`` and
``reproducer`` processes, driven by the worked example's own operator
(:func:`tp_gmm_examples.example_place.run`) with fewer demonstrations and situations and the
demonstrations published as fast as the recorder acknowledges.

Tolerances, from ``make bench-place``'s figures for the same M and K
(``benchmarks/bench_place.py --n-demos 5 --n-components 10``: 10 seeds x 5 new situations, K = 10
as in the parameters file), per situation and against the nominal motion:

* position error, mean over the motion: 48.1 +- 3.3 mm over seeds, largest of the 50
  situations 122 mm -> ``POSITION_MEAN_M`` 0.13 m, the largest plus a margin for what the
  DDS path adds (the attractor's speed bound of 0.5 m/s through GMR's transients, the moves);
* orientation error, mean over the motion: 4.63 +- 0.59 deg, largest 8.5 deg ->
  ``ORIENTATION_MEAN_DEG`` 12 deg; a reproducer that does not command the learned
  orientation is off by 20-70 deg (the benchmark's robot-frame-only model: 71.8 deg);
* the placement is where one frame rules: the benchmark's error curves stay below 2 deg and
  ~1 cm there (10-20 mm in extrapolation) -> ``PLACE_M`` 25 mm and ``PLACE_DEG`` 8 deg from
  the nominal placement on the moved target. Both are below the move of the target (5 cm,
  20 deg): a reproducer that ignored the move fails them, and so does one that computes the
  tool orientation from the object frame (as the dough reproducer did: 9.7 deg on average
  over the motion, within ``ORIENTATION_MEAN_DEG``, but the target's yaw at the placement).
* the start: the reproducer blends from the measured tool pose -> 5 mm (the driver's first
  pose to the first command, after one control period of a follower).
"""
from __future__ import annotations

import pytest

from tp_gmm_core import read_header
from tp_gmm_examples.example_place import parse_args, run

pytestmark = [pytest.mark.ros, pytest.mark.slow]

POSITION_MEAN_M = 0.13
ORIENTATION_MEAN_DEG = 12.0
PLACE_M = 0.025
PLACE_DEG = 8.0
START_M = 0.005


def test_place_task_recorded_trained_and_reproduced_with_moving_frames(ros_domain, tmp_path):
    outcome = run(parse_args(['--driver', 'standin', '--demos', '5', '--cases', '2',
                              '--replay-speed', '0',
                              '--data-root', str(tmp_path), '--bag-dir', 'bags/place',
                              '--domain', str(ros_domain), '--seed', '3']))
    assert outcome.failed == []

    bags = sorted(p.name for p in (tmp_path / 'bags' / 'place').iterdir())
    assert len(bags) == 5, bags
    header = read_header(tmp_path / 'results' / 'example_place_model.npz')
    assert header['model_type'] == 'PoseTPGMM'
    assert 'PoseTPGMM' in outcome.training and '5 demonstrations' in outcome.training

    assert [m.name for m in outcome.metrics] == ['near the demonstrated', 'extrapolation 1']
    for m, rep in zip(outcome.metrics, outcome.reproductions):
        where = f'{m.name}: {m}'
        assert rep.duration == pytest.approx(10.0, abs=0.05), where
        # The commands' movement time, rebuilt from when they were sent, ends at the duration
        # (within scheduling delays: it is then scaled to end there); a loaded host makes the
        # wall-clock span longer (late ticks slow the movement down).
        assert m.movement_time_s == pytest.approx(rep.duration, abs=0.2), where
        assert m.commanded_for_s >= rep.duration - 0.02, where
        assert m.n_commands > 1000, where      # 200 Hz for 10 s; a loaded host drops ticks
        assert m.position_mean_m < POSITION_MEAN_M, where
        assert m.orientation_mean_deg < ORIENTATION_MEAN_DEG, where
        assert m.start_error_m < START_M, where
        # The reproducer followed the moved target: products republished after the move,
        # and the object set down on the moved target, not on the target as it was.
        assert m.moves[0]['frame'] == 'target' and m.products_after_move[0] >= 1, where
        assert m.place_error_m < PLACE_M < m.place_from_original_target_m, where
        assert m.place_orientation_error_deg < PLACE_DEG < \
            m.place_orientation_from_original_deg, where
    assert (tmp_path / 'results' / 'example_place.png').stat().st_size > 10_000
    assert (tmp_path / 'results' / 'example_place.json').is_file()
