"""The two sides of docs/interfaces.md agree, and both follow the document.

``docs/interfaces.md`` is the one definition of the message layouts: its tables marked
``<!-- layout: ... -->`` and ``<!-- strings: ... -->`` are read here, and every encoder and
decoder is checked against them: the nodes' ``tp_gmm_runtime.messages`` (products, impedance
command), the trainer's model message, and the simulated driver's ``wam_sim_bridge.command``
(written on its side, as a real driver would be). Encoding with one side and parsing with the
other binds the two. The QoS the nodes use for the driver's topics (``tp_gmm_runtime.qos``) is
compatible with what the simulator offers.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from std_msgs.msg import MultiArrayDimension

from tp_gmm_core import TPGMM, model_from_bytes, model_io
from tp_gmm_core.frames import yaw_rotation
from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo
from tp_gmm_nodes.dough_vision.detection import REJECTION_REASONS
from tp_gmm_nodes.dough_vision.tracking import DoughTracker
from tp_gmm_nodes.reproduction import tool_orientation
from tp_gmm_nodes.trainer import model_message
from tp_gmm_runtime import messages, qos
from wam_sim_bridge import command, wam_sim
from wam_sim_bridge.sim import Mode

DOC = Path(__file__).resolve().parents[2] / 'docs' / 'interfaces.md'


def _cells(line):
    return [c.strip().strip('`') for c in line.strip().strip('|').split('|')]


def _table(name):
    """The rows (dicts by column) of the table after ``<!-- name -->`` in the document."""
    text = DOC.read_text()
    marker = f'<!-- {name} -->'
    assert text.count(marker) == 1, f'{marker} must be in docs/interfaces.md once'
    lines = text.split(marker, 1)[1].strip('\n').splitlines()
    rows = []
    for line in lines:
        if not line.startswith('|'):
            break
        rows.append(line)
    head = _cells(rows[0])
    return [dict(zip(head, _cells(r))) for r in rows[2:]]


def _value(expr, **sizes):
    """An integer size or offset of the document, e.g. ``1+D+D*D``."""
    assert re.fullmatch(r'[0-9KDN+*() -]+', expr), expr
    return int(eval(expr, {'__builtins__': {}}, sizes))   # only digits, K, D, N, +, - and *


def _dims(name, **sizes):
    return [(r['label'], _value(r['size'], **sizes), _value(r['stride'], **sizes))
            for r in _table(name)]


def _data_offset(section):
    """The ``layout.data_offset = N`` stated in the document's section on ``section``."""
    text = DOC.read_text()
    part = text[text.index(f'### `{section}`'):]
    part = part[:part.index('\n### ', 1)]
    (value,) = re.findall(r'`layout\.data_offset = (\d+)`', part)
    return int(value)


def _fields(name, **sizes):
    """(field, start, size, shape) of each row of a field table; contiguous from 0."""
    out, at = [], 0
    for r in _table(name):
        start, size = _value(r['start'], **sizes), _value(r['size'], **sizes)
        assert start == at, f'{name}: {r["field"]} starts at {start}, expected {at}'
        shape = tuple(_value(v, **sizes) for v in r['shape'].split('x'))
        assert int(np.prod(shape)) == size
        out.append((r['field'], start, size, shape))
        at += size
    return out, at


def _dims_of(msg):
    return [(d.label, d.size, d.stride) for d in msg.layout.dim]


def _command_fields(rng):
    position = rng.uniform([0.3, -0.3, 0.05], [0.7, 0.3, 0.4])
    quaternion = tool_orientation(yaw_rotation(rng.uniform(-3, 3)))
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    stiffness = R @ np.diag(rng.uniform(300, 2000, 3)) @ R.T
    return {'position': position, 'quaternion': quaternion,
            'stiffness': 0.5 * (stiffness + stiffness.T), 'velocity': rng.uniform(-0.3, 0.3, 3)}


def _check_both_sides(msg, fields, values, label):
    """Every documented field of ``msg`` where the table says, as the nodes' decoder and the
    driver's parser read it."""
    data = np.asarray(msg.data)
    decoded = messages.decode_impedance(msg)
    parsed = command.parse_impedance_command(msg.data, dims=_dims_of(msg))
    assert decoded.label == parsed.label == label
    for field, start, size, shape in fields:
        expected = values[field].reshape(shape)
        np.testing.assert_array_equal(data[start:start + size], values[field].ravel())
        np.testing.assert_array_equal(np.reshape(getattr(decoded, field), shape), expected)
        np.testing.assert_allclose(np.reshape(getattr(parsed, field), shape), expected,
                                   rtol=1e-12, atol=1e-15)


def test_the_impedance_command_follows_the_document_on_both_sides(rng):
    fields, total = _fields('layout: impedance_command fields')
    dims = _dims('layout: impedance_command dims')
    assert dims == [(messages.IMPEDANCE_LABEL, messages.IMPEDANCE_SIZE, messages.IMPEDANCE_SIZE)]
    assert dims == [(command.IMPEDANCE_LABEL, command.IMPEDANCE_SIZE, command.IMPEDANCE_SIZE)]
    assert total == messages.IMPEDANCE_SIZE == command.IMPEDANCE_SIZE
    assert _data_offset('/wam/impedance_command') == 0
    for _ in range(20):
        values = _command_fields(rng)
        msg = messages.encode_impedance(**values)
        assert _dims_of(msg) == dims and msg.layout.data_offset == 0
        data = np.asarray(msg.data)
        _check_both_sides(msg, fields, values, messages.IMPEDANCE_LABEL)
        np.testing.assert_array_equal(command.pack_impedance_command(**values), data)
    # An empty layout is accepted too (a command typed with `ros2 topic pub`).
    command.parse_impedance_command(msg.data, dims=[])


def _command_v2_fields(rng):
    values = _command_fields(rng)
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    Kr = R @ np.diag(rng.uniform(1, 60, 3)) @ R.T
    values.update(rotational_stiffness=0.5 * (Kr + Kr.T),
                  angular_velocity=rng.uniform(-1, 1, 3),
                  damping_ratio=np.array([rng.uniform(0.3, 1.5)]), stiffness_frame=np.array([0]))
    return values


def test_the_6d_impedance_command_follows_the_document_on_both_sides(rng):
    fields, total = _fields('layout: impedance_command_v2 fields')
    dims = _dims('layout: impedance_command_v2 dims')
    assert dims == [(messages.IMPEDANCE_V2_LABEL, messages.IMPEDANCE_V2_SIZE,
                     messages.IMPEDANCE_V2_SIZE)]
    assert dims == [(command.IMPEDANCE_V2_LABEL, command.IMPEDANCE_V2_SIZE,
                     command.IMPEDANCE_V2_SIZE)]
    assert total == messages.IMPEDANCE_V2_SIZE == command.IMPEDANCE_V2_SIZE
    for _ in range(20):
        values = _command_v2_fields(rng)
        kwargs = dict(values, damping_ratio=float(values['damping_ratio'][0]),
                      stiffness_frame=int(values['stiffness_frame'][0]))
        msg = messages.encode_impedance_v2(**kwargs)
        assert _dims_of(msg) == dims and msg.layout.data_offset == 0
        data = np.asarray(msg.data)
        _check_both_sides(msg, fields, values, messages.IMPEDANCE_V2_LABEL)
        np.testing.assert_array_equal(command.pack_impedance_command_v2(**kwargs), data)
        # the attractor frame: the driver turns both stiffnesses into wam_base
        in_attractor = messages.encode_impedance_v2(**dict(kwargs, stiffness_frame=1))
        turned = command.parse_impedance_command(in_attractor.data, dims=dims)
        R = turned.rotation
        np.testing.assert_allclose(turned.rotational_stiffness,
                                   R @ values['rotational_stiffness'] @ R.T, atol=1e-9)
    command.parse_impedance_command(msg.data, dims=[])
    assert messages.decode_impedance(msg).label == messages.IMPEDANCE_V2_LABEL


def _products(rng, k, d, kind='position'):
    weights = rng.dirichlet(np.ones(k))
    means = rng.standard_normal((k, d))
    tangent = d
    if kind == 'pose':
        means[:, 4:] /= np.linalg.norm(means[:, 4:], axis=1, keepdims=True)
        tangent = d - 1
    L = rng.standard_normal((k, tangent, tangent))
    return weights, means, L @ np.swapaxes(L, 1, 2) + np.eye(tangent)


@pytest.mark.parametrize('k, p, d, kind, tables', [
    (1, 1, 2, 'position', 'products'), (3, 2, 4, 'position', 'products'),
    (6, 3, 4, 'position', 'products'), (1, 1, 8, 'pose', 'products pose'),
    (12, 3, 8, 'pose', 'products pose')])
def test_the_products_follow_the_document(rng, k, p, d, kind, tables):
    header = _table('layout: products header')
    fields, row = _fields(f'layout: {tables} row', D=d)
    dims = _dims(f'layout: {tables} dims', K=k, D=d)
    weights, means, covs = _products(rng, k, d, kind)
    values = {'weights': weights, 'means': means, 'covariances': covs}
    msg = messages.encode_products(weights, means, covs, frames_stamp=1234.5, frames_seq=17,
                                   n_frames=p, kind=kind)
    assert _dims_of(msg) == dims and dims[1][1] == row
    offset = _data_offset('/tp_gmm/products')
    assert msg.layout.data_offset == offset == len(header)
    data = np.asarray(msg.data)
    assert data.size == offset + k * row
    head = {r['field']: data[int(r['index'])] for r in header}
    assert head == {'frames_stamp': 1234.5, 'frames_seq': 17.0, 'n_components': k,
                    'n_frames': p, 'n_dims': d,
                    'model_kind': messages.PRODUCT_KINDS.index(kind)}
    assert f'{head["model_kind"]:.0f}: {kind}' in _table('layout: products header')[5]['content']
    body = data[offset:].reshape(k, row)
    decoded = messages.decode_products(msg)
    for field, start, size, shape in fields:
        np.testing.assert_array_equal(body[:, start:start + size],
                                      values[field].reshape(k, size))
        np.testing.assert_array_equal(getattr(decoded, field), values[field].reshape(k, *shape)
                                      if shape != (1,) else values[field])
    assert (decoded.frames_stamp, decoded.frames_seq) == (1234.5, 17)
    assert (decoded.n_frames, decoded.kind) == (p, kind)


def test_products_readers_follow_the_documents_rules_for_extensions(rng):
    weights, means, covs = _products(rng, 3, 4)
    msg = messages.encode_products(weights, means, covs, frames_stamp=2.0, frames_seq=5,
                                   n_frames=2)
    # A header field appended later: the body is found at data_offset, the fields known kept.
    longer = messages.encode_products(weights, means, covs, frames_stamp=2.0, frames_seq=5,
                                      n_frames=2)
    longer.layout.data_offset = msg.layout.data_offset + 1
    cut = msg.layout.data_offset
    longer.data = list(msg.data[:cut]) + [99.0] + list(msg.data[cut:])
    a, b = messages.decode_products(msg), messages.decode_products(longer)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    # The first version (fields 0-1 only, data_offset 2) is read too.
    first = messages.encode_products(weights, means, covs, frames_stamp=2.0, frames_seq=5,
                                     n_frames=2)
    first.layout.data_offset = 2
    first.data = list(msg.data[:2]) + list(msg.data[cut:])
    old = messages.decode_products(first)
    np.testing.assert_array_equal(old.covariances, covs)
    assert (old.frames_seq, old.n_frames) == (5, 0)
    # Another body (new labels) is refused, not guessed at.
    for index, label in ((0, 'component_frame'), (1, 'weight_mean_cov_v9')):
        other = messages.encode_products(weights, means, covs, frames_stamp=2.0, frames_seq=5,
                                         n_frames=2)
        dim = other.layout.dim[index]
        other.layout.dim[index] = MultiArrayDimension(label=label, size=dim.size,
                                                      stride=dim.stride)
        with pytest.raises(ValueError, match='not a products message'):
            messages.decode_products(other)


def test_the_model_message_follows_the_document(rng):
    demos = [dough_rolling_demo(Dough(0.5 + 0.1 * i, 0.0, 0.3 * i), rng=rng, duration=2.0,
                                rate=20.0) for i in range(2)]
    X, A, b, lengths = dataset_from_demos(demos)
    model = TPGMM(2, max_iter=3).fit(X, A, b, lengths=lengths)
    data = model_io.model_to_bytes(model)
    msg = model_message(data)
    assert _dims_of(msg) == _dims('layout: model dims', N=len(data))
    assert msg.layout.data_offset == _data_offset('/tp_gmm/model') == 0
    assert _table('layout: model dims')[0]['label'] == model_io.FORMAT_NAME
    assert bytes(msg.data) == data                       # what the reproducer loads
    np.testing.assert_array_equal(model_from_bytes(bytes(msg.data)).means_, model.means_)


def _values(name):
    return [r['value'] for r in _table(f'strings: {name}')]


def test_the_status_and_mode_strings_are_the_documents():
    assert _values('/wam/mode') == [m.value for m in Mode]
    assert _values('/wam/command_status') == ['accepted: <layout>', 'rejected: <reason>']
    assert _values('/dough/status') == ['tracking', 'lost: <reason>']
    reasons = [r['reason'] for r in _table('strings: /dough/status reasons')]
    assert set(REJECTION_REASONS) <= set(reasons)
    assert DoughTracker.INITIAL_STATUS.removeprefix('lost: ') in reasons
    assert {'no camera model', 'bad image', 'no camera image for <image_timeout> s'} <= \
        set(reasons)


@pytest.mark.parametrize(
    'offered, requested',
    [
        (wam_sim.QOS_LATCHED, qos.LATCHED),  # /camera/pose, /wam/mode_state
        (wam_sim.QOS_STATE, qos.LATEST),  # /wam/tool_pose as the reproducer reads it
        (wam_sim.QOS_STATE, qos.COLLECT),  # /wam/tool_pose, /wam/joint_states collected
        (wam_sim.QOS_SENSOR, qos.SENSOR),  # /camera/image_raw, /camera/camera_info
        (
            qos.RELIABLE,
            wam_sim.QOS_COMMAND,
        ),  # /wam/impedance_command, /wam/mode from the reproducer
    ],
)
def test_the_driver_and_the_nodes_use_compatible_qos(offered, requested):
    """A subscription matches only if it asks no more than the publisher offers."""
    if requested.reliability == ReliabilityPolicy.RELIABLE:
        assert offered.reliability == ReliabilityPolicy.RELIABLE
    if requested.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        assert offered.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert (
        requested.reliability == offered.reliability and requested.durability == offered.durability
    )


def test_the_gripper_strings_of_the_place_scene_are_the_documents():
    from wam_sim_bridge.place_sim import GRIPPER_STATES
    assert _values('/wam_sim/gripper') == list(GRIPPER_STATES)
