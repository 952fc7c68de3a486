"""Run-time steering messages and their state, without ROS (tp_gmm_runtime.messages, .steering)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from visualization_msgs.msg import Marker

from tp_gmm_core.retrieval.steering import KeepOutRegion, ViaPoint
from tp_gmm_nodes.steering import RunTimeSteering
from tp_gmm_runtime.messages import (
    STEERING_FIELDS,
    decode_steering,
    encode_steering,
    steering_markers,
)

FRAMES = ('robot', 'object', 'target')


def _steering():
    return RunTimeSteering(FRAMES, 'wam_base')


def test_messages_round_trip_and_name_items():
    text = encode_steering(
        via_points=[{'name': 'up', 'frame': 'target', 'position': np.array([0.0, 0.0, 0.1]),
                     'phase': 0.5, 'orientation': [0, 0, 0, 1.0], 'tolerance': 0.003,
                     'angular_tolerance_deg': 1.0}],
        keep_out=[{'name': 'box', 'frame': 'object', 'centre': [0.1, 0, 0],
                   'half_extents': [0.02, 0.02, 0.03], 'radius': 0.005}], remove=['old'])
    req = decode_steering(text)
    assert req.via_points[0]['position'] == [0.0, 0.0, 0.1] and req.remove == ('old',)
    assert not req.clear and decode_steering(encode_steering(clear=True)).clear
    s = _steering()
    s.vias = {'old': ViaPoint([0, 0, 0.2], time=1.0, name='old')}
    vias, regions = s.proposal(req)
    assert list(vias) == ['up'] and list(regions) == ['box']
    up, box = vias['up'], regions['box']
    assert up.frame == 2 and up.phase == 0.5 and up.tolerance == 0.003
    assert up.angular_tolerance == pytest.approx(math.radians(1.0))
    assert box.frame == 1 and box.radius == 0.005
    np.testing.assert_allclose(box.half_extents, [0.02, 0.02, 0.03])
    assert 'old' in s.vias                                   # a proposal changes nothing
    s.commit((vias, regions))
    assert s.via_points == (up,) and s.keep_out == (box,)
    assert s.describe() == "via-point 'up' in target, keep-out 'box' in object"
    for base in ('', 'base', 'wam_base'):
        r = s.proposal(decode_steering(encode_steering(keep_out=[
            {'name': 'b', 'frame': base, 'centre': [0, 0, 0], 'radius': 0.1}])))[1]['b']
        assert r.frame is None
    cleared = s.proposal(decode_steering(encode_steering(clear=True, via_points=[
        {'name': 'v', 'position': [0, 0, 0], 'time': 1.0}])))
    assert list(cleared[0]) == ['v'] and cleared[1] == {}


@pytest.mark.parametrize('text, match', [
    ('{"via_points": 3', 'not JSON'),
    ('[1, 2]', 'one JSON object'),
    ('{"via": []}', r'unknown key\(s\) via'),
    ('{"via_points": [{"name": "a", "pos": [0, 0, 0]}]}', r'unknown field\(s\) pos'),
    ('{"keep_out": [{"centre": [0, 0, 0], "radius": 1}]}', 'needs a non-empty "name"'),
    ('{"remove": "a"}', 'remove must be a list of names'),
    ('{"clear": 1}', 'clear must be true or false'),
])
def test_bad_messages_are_refused_in_one_line(text, match):
    with pytest.raises(ValueError, match=match) as err:
        decode_steering(text)
    assert '\n' not in str(err.value)


@pytest.mark.parametrize('item, match', [
    ({'via_points': [{'name': 'v', 'frame': 'table', 'position': [0, 0, 0], 'time': 1}]},
     "'v': unknown frame 'table' \\(task frames: robot, object, target; or the base"),
    ({'via_points': [{'name': 'v', 'position': [0, float('nan'), 0], 'time': 1}]},
     "via-point 'v': .*NaN"),
    ({'via_points': [{'name': 'v', 'position': [0, 0, 0]}]},
     "via-point 'v': a via-point needs exactly one of time"),
    ({'via_points': [{'name': 'v', 'position': 'here', 'time': 1}]},
     "via-point 'v': position must be a list of numbers"),
    ({'via_points': [{'name': 'v', 'position': [0, 0, 0], 'time': True}]},
     'time must be a number'),
    ({'keep_out': [{'name': 'k', 'centre': [0, 0, 0], 'radius': -1}]},
     "keep-out region 'k'"),
    ({'keep_out': [{'name': 'k', 'centre': [0, 0, 0], 'radius': 0.1,
                    'orientation': [0, 0, 0, 2]}]}, "keep-out region 'k': .*unit"),
    ({'keep_out': [{'name': 'x', 'centre': [0, 0, 0], 'radius': 0.1}],
      'via_points': [{'name': 'x', 'position': [0, 0, 0], 'time': 1}]},
     "'x' names both a via-point and a keep-out region"),
    ({'remove': ['ghost']}, "nothing named 'ghost' to remove \\(have: kept\\)"),
])
def test_bad_items_are_refused_in_one_line_and_nothing_changes(item, match):
    s = _steering()
    kept = KeepOutRegion([0, 0, 0.5], radius=0.1, name='kept')
    s.commit(({}, {'kept': kept}))
    with pytest.raises(ValueError, match=match) as err:
        s.proposal(decode_steering(encode_steering(**item)))
    assert '\n' not in str(err.value)
    assert s.keep_out == (kept,) and s.via_points == ()


def test_markers_are_where_the_items_are_in_the_base_frame():
    s = _steering()
    A = np.tile(np.eye(4), (3, 1, 1))
    b = np.zeros((3, 4))
    b[2, 1:] = [0.5, 0.2, 0.1]                        # the target frame, moved
    A[2, 1:, 1:] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # and turned 90 deg about z
    s.commit(({'v': ViaPoint([0.1, 0, 0], time=1.0, frame=2, tolerance=0.008)},
               {'ball': KeepOutRegion([0, 0, 0.3], radius=0.05),
                'box': KeepOutRegion([0, 0, 0], half_extents=[0.02, 0.03, 0.04], frame=2)}))
    vias, regions = s.markers(A, b)
    np.testing.assert_allclose(vias[0][0], [0.5, 0.3, 0.1], atol=1e-12)
    msg = steering_markers(vias, regions, frame_id='wam_base')
    clear, via, ball, box = msg.markers
    assert clear.action == Marker.DELETEALL and clear.ns == via.ns == 'tp_gmm_steering'
    assert via.type == Marker.SPHERE and via.scale.x == pytest.approx(0.016)
    assert ball.type == Marker.SPHERE and ball.scale.x == pytest.approx(0.1)
    assert box.type == Marker.CUBE and box.pose.position.x == pytest.approx(0.5)
    assert [box.scale.x, box.scale.y, box.scale.z] == pytest.approx([0.04, 0.06, 0.08])
    assert abs(box.pose.orientation.z) == pytest.approx(math.sqrt(0.5))


def test_every_field_is_a_known_one():
    assert set(STEERING_FIELDS) == {'via_points', 'keep_out'}
