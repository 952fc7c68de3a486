"""The main job end to end, as `make demo` runs it (every node its own process over DDS)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tp_gmm_core import TPGMM
from tp_gmm_nodes.bag_io import find_bags, read_bag

pytestmark = [pytest.mark.ros, pytest.mark.sim, pytest.mark.slow]


def test_demo_teaches_trains_reproduces_and_reports(tmp_path, ros_domain):
    res = subprocess.run([sys.executable, '-m', 'tp_gmm_examples.demo_pipeline', '--data-root',
                          str(tmp_path),
                          '--domain', str(ros_domain)], capture_output=True, text=True,
                          timeout=600)
    print(res.stdout[-5000:])
    assert res.returncode == 0, res.stdout[-5000:] + res.stderr[-3000:]
    assert 'all steps succeeded' in res.stdout
    assert 'every process stopped cleanly' in res.stdout

    # One complete bag per demonstration, with the three topics at their rates.
    bags, ignored = find_bags(next((tmp_path / 'bags').glob('run_*')))
    assert len(bags) == 4 and not ignored
    for bag in bags:
        read = read_bag(bag)
        assert read.summary.state == 'complete'
        counts = {name: topic.count for name, topic in read.summary.topics.items()}
        assert (
            counts['/wam/tool_pose'] > 3000
            and counts['/wam/joint_states'] > 3000
            and counts['/dough/pose'] > 20
        )

    model = TPGMM.load(tmp_path / 'results' / 'demo_model.npz')
    assert model.n_demonstrations_ == 4 and model.selection_['criterion'] == 'cv'
    # The recordings span the 8 s demonstrations and a little before and after.
    assert 8.0 <= model.training_metadata_['t_max'] < 9.0

    metrics = json.loads((tmp_path / 'results' / 'demo_metrics.json').read_text())
    assert metrics['failed'] == []
    assert (f'trained TPGMM: K={model.n_components},' in metrics['training']
            and 'chosen by cv among 2..20' in metrics['training'])
    runs = {r['name']: r for r in metrics['runs']}
    assert len(runs) == 5
    for run in runs.values():
        assert run['elongation_m'] > 0.15, run                       # rolled on the (true) dough
        assert run['rolled_minor_m'] > 2 * run['rolled_major_m'], run
        assert run['detection_position_error_m'] < 0.005 and run['detection_angle_error_deg'] < 3.0
        # It starts where the robot is, and no step of the attractor is above the bound.
        assert run['start_error_m'] < 0.01, run
        assert run['node_attractor_speed_m_s'] <= 0.5 + 1e-9, run
    assert runs['demonstrated']['rmse_vs_demonstration_m'] < 0.1
    for name in ('demo_top_view.png', 'demo_camera_view.png', 'demo_paths.npz'):
        assert (tmp_path / 'results' / name).stat().st_size > 10_000, name
    _check_scene(tmp_path / 'results', res.stdout)


def _check_scene(results, stdout):
    """The live view ran beside the nodes: its scene opens with the mcap reader, every scene
    channel with its schema and messages, and the run said where it is and how to look live."""
    from mcap.reader import make_reader

    from tp_gmm_nodes.scene import CHANNELS
    with open(results / 'demo_scene.mcap', 'rb') as f:
        summary = make_reader(f).get_summary()
    schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    counts = {summary.channels[i].topic: n
              for i, n in summary.statistics.channel_message_counts.items()}
    for key in ('frames', 'gaussians', 'path', 'attractor', 'tool_path', 'demonstrations',
                'objects', 'robot'):
        topic = CHANNELS[key].topic
        assert schemas[topic].name == 'foxglove.SceneUpdate', topic
        assert schemas[topic].encoding == 'protobuf' and counts.get(topic, 0) > 0, topic
    assert schemas[CHANNELS['transforms'].topic].name == 'foxglove.FrameTransforms'
    assert counts[CHANNELS['tracking'].topic] > 100          # five movements of commands
    assert 'live view of this run: ws://' in stdout
    assert 'demo_scene.mcap (open it in Foxglove' in stdout
    assert (results / 'demo_scene_view.png').stat().st_size > 10_000
