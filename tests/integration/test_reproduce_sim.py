"""The simulated robot rolls a dough placed at a pose it was never shown.

A TP-GMM trained on the shipped demonstrations (``bags/sample``, recorded by the pipeline
itself) drives the real processes: ``wam_sim`` (PyBullet WAM, camera), ``dough_detector``
(the dough frame comes from the camera, not from the simulator's ground truth) and
``reproducer`` (Eq. 5 products + GMR -> impedance commands at 200 Hz).
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import pytest

from tp_gmm_core.tasks import Dough
from tp_gmm_examples.demo_pipeline import TRAIN_DOUGHS, Pipeline, Situation
from tp_gmm_examples.demo_report import evaluate
from tp_gmm_nodes.training import TrainingConfig, train

pytestmark = [pytest.mark.ros, pytest.mark.sim, pytest.mark.slow]
REPO = Path(__file__).resolve().parents[2]


def test_rolls_a_dough_at_an_unseen_pose_and_angle(tmp_path, ros_domain):
    result = train(TrainingConfig(bag_dir=str(REPO / 'bags' / 'sample'), data_root='/',
                                  output_path=str(tmp_path / 'model.npz')))
    assert result.n_demonstrations == 4
    # Beyond the demonstrated area (x 0.50-0.66, y -0.10-0.12) and at a yaw never shown (-35..60
    # deg).
    unseen = Dough(0.48, -0.32, math.radians(-75))
    assert min(math.hypot(unseen.x - d.x, unseen.y - d.y) for d in TRAIN_DOUGHS) > 0.2
    args = argparse.Namespace(command='reproduce', gui=False, data_root=str(tmp_path),
                              bag_dir=None,
                              model=str(tmp_path / 'model.npz'), results='results',
                              domain=ros_domain,
                              param=[], attach=False)
    pipeline = Pipeline(args)
    try:
        pipeline.start(['wam_sim', 'dough_detector', 'reproducer'])
        pipeline.connect()
        pipeline.wait('the simulator and the detector',
                      lambda: pipeline.dough_status.last is not None and len(pipeline.truth) > 0,
                      60)
        run = pipeline.reproduce(Situation('unseen', 'extrapolation', unseen))
    finally:
        clean = pipeline.stop()
    m = evaluate(run)
    print(f'elongation {m.elongation_m:.3f} m (minor {m.rolled_minor_m:.3f}, major '
          f'{m.rolled_major_m:.3f}), tracking {m.tracking_rmse_m:.3f} m, '
          f'centre distance {m.rolling_distance_to_centre_mean_m:.3f} m, detection '
          f'{1000 * m.detection_position_error_m:.1f} mm / {m.detection_angle_error_deg:.2f} deg')
    assert clean
    assert m.detection_position_error_m < 0.005 and m.detection_angle_error_deg < 3.0
    # It rolls on this dough, along its minor axis: the nominal demonstrated motion scores 0.30 m.
    assert m.elongation_m > 0.2
    assert m.rolled_minor_m > 3 * m.rolled_major_m
    assert m.rolling_distance_to_centre_mean_m < 0.08      # on the dough (minor semi-axis 0.10 m)
    assert m.max_penetration_m < 0.01                      # never pushed into the dough
