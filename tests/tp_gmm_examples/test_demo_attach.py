"""``demo_pipeline --attach``: the bags are read where the running recorder writes them.

After ``ros2 launch`` the recorder writes to its own ``bag_dir``; the demo used to look in
``bags/run_<time>/`` and drew a top view without demonstrations while reporting success.
"""
from __future__ import annotations

import pytest

from tp_gmm_examples.demo_pipeline import Pipeline, StepFailed, _demo_runs_from_bags, parse_args
from tp_gmm_nodes.launching import node_command

from synthetic_bags import make_demos, write_demo_bag

pytestmark = pytest.mark.ros


def test_attach_asks_the_running_recorder_for_its_bag_dir(processes, ros_domain, tmp_path,
                                                          monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(ros_domain))      # how --attach finds the nodes
    recorder = processes.start('demo_recorder', node_command('tp_gmm_nodes.demo_recorder', params={
        'data_root': str(tmp_path), 'bag_dir': 'launched/bags'}))
    pipeline = Pipeline(parse_args(['--attach', '--data-root', str(tmp_path),
                                    '--attach-timeout', '30']))
    try:
        pipeline.connect()
        folder = pipeline.recorder_bag_dir()
        assert folder == tmp_path / 'launched' / 'bags', recorder.output()
        # What the figure shows is read from there; elsewhere, the step fails with the reason.
        with pytest.raises(StepFailed, match='does not exist or is not a folder'):
            _demo_runs_from_bags(folder)
        folder.mkdir(parents=True)
        with pytest.raises(StepFailed, match='no usable bag in'):
            _demo_runs_from_bags(folder)
        demo = make_demos(1, seed=2)[0]
        write_demo_bag(folder / 'demo_001', demo)
        runs = _demo_runs_from_bags(folder)
        assert len(runs) == 1
        assert runs[0].x[[0, -1]] == pytest.approx(demo.x[[0, -1]])   # resampled at 50 Hz
        # No recorder running: the step fails with the reason instead of guessing a folder.
        assert processes.stop('demo_recorder') == 0
        pipeline.args.attach_timeout = 2.0
        with pytest.raises(StepFailed, match="cannot read the running recorder's bag_dir"):
            pipeline.recorder_bag_dir()
    finally:
        pipeline.stop()
