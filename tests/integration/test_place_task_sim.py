"""The worked example on the simulated WAM: taught in teach mode, trained, reproduced, measured.

The three-frame approach-and-place task of ``config/place/place_task.yaml`` with the
``wam_sim`` process in its place scene as the arm (its topics remapped to the file's
``/arm/...``), driven by the worked example's own operator
(:func:`tp_gmm_examples.example_place.run`, ``--driver sim``, its default) with 5
demonstrations of the simulated teacher and one new situation, the target moved during the
movement. What is asserted is **measured**: the tool poses the simulator published and where
the object ended up in PyBullet.

Tolerances (``make example-place``'s figures, README "A new task"; the goals of issue 24 are
printed by the example, not asserted here):

* the measured tool orientation against the commanded one: the 6-D impedance control follows
  it within 1.2-1.6 deg RMS in the example's situations -> ``TRACKING_DEG`` 3 deg RMS (the
  goal); a driver that kept the pin vertical would be off by the carry's 25 deg tilt
  (about 10 deg RMS);
* against the nominal motion, position and orientation: the commanded path's own error (the
  model's, 30-60 mm RMSE, 2-3 deg mean) plus the tracking -> ``POSITION_RMSE_M`` 0.10 m,
  ``ORIENTATION_RMS_DEG`` 8 deg;
* the object placed on the moved target, released: 3-10 mm and below 1 deg from the nominal
  placement in the example -> ``PLACE_M`` 25 mm and ``PLACE_DEG`` 8 deg, both below the
  move of the target (5 cm, 20 deg), so an object left on the target as it was fails them;
* the movement starts where the arm is: the first command within ``START_M`` 5 mm of the
  measured tool.
"""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import quaternion as quat
from tp_gmm_core import read_header
from tp_gmm_examples.example_place import parse_args, run

pytestmark = [pytest.mark.ros, pytest.mark.sim, pytest.mark.slow]

TRACKING_DEG = 3.0
POSITION_RMSE_M = 0.10
ORIENTATION_RMS_DEG = 8.0
PLACE_M = 0.025
PLACE_DEG = 8.0
START_M = 0.005


def test_place_task_taught_trained_and_reproduced_on_the_simulated_wam(ros_domain, tmp_path):
    outcome = run(parse_args(['--demos', '5', '--cases', '1', '--data-root', str(tmp_path),
                              '--bag-dir', 'bags/place', '--domain', str(ros_domain),
                              '--seed', '3']))
    assert outcome.failed == []
    assert 'wam_sim: stopped after' in outcome.simulator

    # Taught: one bag per demonstration of the simulated teacher, the arm's own motion, the
    # tool turning as the task says (the carry's turn to the target and its tilt).
    bags = sorted(p.name for p in (tmp_path / 'bags' / 'place').iterdir())
    assert len(bags) == 5, bags
    for demo in outcome.demos:
        assert demo.t[-1] > 9.5 and len(demo.t) > 4500          # 10 s at 500 Hz, measured
        assert np.degrees(quat.angle_between(demo.q, demo.q[0])).max() > 20
    header = read_header(tmp_path / 'results' / 'example_place_model.npz')
    assert header['model_type'] == 'PoseTPGMM'

    (m,), (rep,) = outcome.metrics, outcome.reproductions
    where = f'{m.name}: {m}'
    assert m.measured is not None and m.placed is not None, where
    assert m.measured['n_poses'] > 4000, where          # the measured poses of the movement
    assert m.measured['tracking_orientation_rms_deg'] < TRACKING_DEG, where
    assert m.measured['position_rmse_m'] < POSITION_RMSE_M, where
    assert m.measured['orientation_rms_deg'] < ORIENTATION_RMS_DEG, where
    assert np.linalg.norm(rep.x[0] - rep.tool_start) < START_M, where
    # Grasped, carried, set down on the moved target and let go.
    assert m.moves[0]['frame'] == 'target' and m.products_after_move[0] >= 1, where
    assert m.placed['gripper'] == 'open', where
    assert m.placed['error_m'] < PLACE_M < m.placed['from_original_m'], where
    assert m.placed['error_deg'] < PLACE_DEG < m.placed['from_original_deg'], where
    assert (tmp_path / 'results' / 'example_place.png').stat().st_size > 10_000
