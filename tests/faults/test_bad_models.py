"""Bad input: damaged, tampered and hostile model files, through TPGMM.load and the reproducer.

The plain-library cases (truncated, wrong version, wrong shapes, non-SPD, NaN, an object
array inside) are proven one by one in ``tests/tp_gmm_core/test_model_io.py``; here:

* the same files, and hostile ones (header values of the wrong JSON type, a model of the
  wrong task, a compressed file that expands far beyond the size limit, raw pickles), reach
  a running ``reproducer`` process: each is rejected with its reason in the log, the node
  stays up and keeps serving the last good model, and nothing is ever unpickled (the pickles
  would create a marker file if they were);
* property-based (hypothesis): ``TPGMM.load`` on random bytes, on randomly damaged model files
  and on model files with random headers and random arrays raises nothing but ``ValueError``.
"""
from __future__ import annotations

import io
import json
import pickle
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tp_gmm_core import TPGMM, load_model
from tp_gmm_core.model_io import MAX_FILE_BYTES

pytestmark = pytest.mark.faults


class _Marker:
    """Unpickling this creates a file: proof that something was unpickled."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, 'w'))


@pytest.fixture(scope='module')
def good(tmp_path_factory):
    from fault_helpers import small_model
    path = tmp_path_factory.mktemp('good') / 'model.npz'
    small_model(path)
    return path


def _content(path):
    with np.load(path, allow_pickle=False) as npz:
        content = {k: npz[k] for k in npz.files}
    return content, json.loads(content['header'].tobytes())


def _npz_bytes(content, header=None, compressed=False):
    content = dict(content)
    if header is not None:
        content['header'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **content)
    return buf.getvalue()


def _bomb_bytes(content, header, n):
    """An .npz whose ``log_likelihood_trace`` is n zeros (8n bytes), compressed: a small file that
    expands far beyond the size limit (written in chunks, never held in memory)."""
    header = dict(header, arrays=dict(header['arrays'], log_likelihood_trace=[n]))
    content = dict(content, header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
    content.pop('log_likelihood_trace', None)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, 'w', compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in content.items():
            with zf.open(f'{name}.npy', 'w') as f:
                np.lib.format.write_array(f, np.asarray(arr), allow_pickle=False)
        with zf.open('log_likelihood_trace.npy', 'w', force_zip64=True) as f:
            np.lib.format.write_array_header_2_0(f, {'descr': '<f8', 'fortran_order': False,
                                                     'shape': (n,)})
            chunk = bytes(8 * 1_000_000)
            for start in range(0, n, 1_000_000):
                f.write(chunk[:8 * min(1_000_000, n - start)])
    return buf.getvalue()


def bad_models(good, marker):
    """``(name, bytes, expected reason fragment)`` of every bad model the suite tries."""
    data = good.read_bytes()
    content, header = _content(good)
    k = header['n_components']
    covs = content['covariances'].copy()
    covs[1, 1] = -np.eye(4)
    means_nan = content['means'].copy()
    means_nan[0, 0, 1] = np.nan
    with_object = dict(content)
    with_object['priors'] = np.array([_Marker(marker)], dtype=object)
    other_task = TPGMM(2).fit(np.c_[np.linspace(0, 1, 40), np.sin(np.linspace(0, 3, 40)),
                                    np.zeros(40)],
                              np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)))
    return [
        ('truncated', data[:len(data) // 2], 'damaged or truncated'),
        ('wrong version', _npz_bytes(content, dict(header, format_version=99)),
         'format version 99 is not supported'),
        ('wrong shapes', _npz_bytes(dict(content, means=np.zeros((k, 2, 3))),
                                    dict(header, arrays=dict(header['arrays'], means=[k, 2, 3]))),
         "array 'means' has shape (6, 2, 3), expected (6, 2, 4)"),
        ('non-SPD covariance', _npz_bytes(dict(content, covariances=covs)), 'positive definite'),
        ('NaN', _npz_bytes(dict(content, means=means_nan)), "array 'means' contains NaN"),
        ('pickled object inside', _npz_bytes(with_object), 'pickle'),
        ('a raw pickle', pickle.dumps(_Marker(marker)),
         'not a model file (not an .npz archive; pickled'),
        ('header value of the wrong type', _npz_bytes(content, dict(header, fit=dict(header['fit'],
                                                                                     n_iter=None))),
         'header'),
        ('decompression bomb', _bomb_bytes(content, header, MAX_FILE_BYTES // 8 + 1),
         'expands to'),
        ('a model of another task', other_task.to_bytes(), 'the reproducer needs D = 4'),
    ]


@pytest.fixture(scope='module')
def marker(tmp_path_factory):
    return tmp_path_factory.mktemp('marker') / 'UNPICKLED'


@pytest.fixture(scope='module')
def cases(good, marker):
    return bad_models(good, marker)


# ----------------------------------------------------------------------------- the node
@pytest.mark.ros
def test_the_reproducer_rejects_every_bad_model_and_keeps_serving(processes, ros_context, good,
                                                                  cases, marker,
                                                                  tmp_path):
    from std_msgs.msg import Float64MultiArray, String, UInt8MultiArray

    from tp_gmm_core.tasks import Dough, task_frames
    from tp_gmm_nodes.launching import node_command
    from tp_gmm_runtime.messages import decode_products

    from fault_helpers import dough_pose
    from ros_helpers import LATCHED, RosClient, wait_for

    pickled = tmp_path / 'model.pkl'
    pickled.write_bytes(pickle.dumps(_Marker(marker)))
    proc = processes.start('reproducer', node_command('tp_gmm_nodes.reproducer',
                                                      params={'model_path': str(pickled)}))
    client = RosClient(ros_context, 'bad_model_test')
    try:
        status = client.collect('/reproducer/status', String, LATCHED)
        products = client.collect('/tp_gmm/products', Float64MultiArray, LATCHED)
        assert proc.wait_for_output('rejected model_path', 120), proc.output()
        assert 'not a model file' in proc.output() and not marker.exists()
        model_pub = client.publisher('/tp_gmm/model', UInt8MultiArray, LATCHED)
        dough_pub = client.publisher('/dough/pose', type(dough_pose(0, 0, 0)))
        model_pub.publish(UInt8MultiArray(data=good.read_bytes()))
        assert wait_for(lambda: status.last is not None
                        and status.last.data == 'idle: model loaded', 60), proc.output()
        dough = Dough(0.6, 0.1, 0.5)
        assert wait_for(lambda: (dough_pub.publish(dough_pose(dough.x, dough.y, dough.yaw)),
                                 len(products) > 0)[1], 60)
        A, b = task_frames(dough, 1)
        # what the served retrieval publishes (lqt: the products with frame relevance)
        from tp_gmm_nodes.reproduction import ReproducerConfig, make_retriever
        served = make_retriever(TPGMM.load(good), ReproducerConfig())
        expected = served.products(A[0], b[0]).means

        for i, (name, data, reason) in enumerate(cases, start=1):
            model_pub.publish(UInt8MultiArray(data=data))
            assert wait_for(
                lambda: (
                    proc.output().count('rejected the model from /tp_gmm/model') >= i
                    or not proc.running
                ),
                60,
            ), f'{name}: no rejection logged\n{proc.output()[-3000:]}'
            assert proc.running, f'{name}: the reproducer died\n{proc.output()[-3000:]}'
            line = proc.output().split('rejected the model from /tp_gmm/model')[i].split('\n')[0]
            assert reason in line, f'{name}: {line}'
        assert not marker.exists(), 'something was unpickled'
        assert status.last.data == 'idle: model loaded'
        np.testing.assert_allclose(decode_products(products.last).means, expected, atol=1e-12)
        print(f'{len(cases) + 1} bad models rejected by the running reproducer:',
              ', '.join(['raw pickle as model_path'] + [c[0] for c in cases]))
    finally:
        client.close()
    assert processes.stop('reproducer') == 0


def test_tpgmm_load_rejects_every_bad_model_with_a_value_error(cases, marker, tmp_path):
    for name, data, reason in cases:
        if name == 'a model of another task':
            continue          # a valid file; only the reproducer refuses it (tested above)
        with pytest.raises(ValueError) as info:
            TPGMM.load(data)
        assert reason in str(info.value), f'{name}: {info.value}'
        path = tmp_path / f'{name}.npz'
        path.write_bytes(data)
        with pytest.raises(ValueError, match='model file'):
            TPGMM.load(path)
    assert not marker.exists()


# ------------------------------------------------------------------------ properties
def _only_value_error(source) -> None:
    try:
        load_model(source)
    except ValueError:
        pass


@settings(max_examples=300, deadline=None)
@given(data=st.one_of(st.binary(max_size=2000),
                      st.binary(max_size=2000).map(lambda b: b'PK\x03\x04' + b)))
def test_load_on_random_bytes_raises_only_value_error(data):
    _only_value_error(data)


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_load_on_randomly_damaged_files_raises_only_value_error(good, data):
    raw = bytearray(good.read_bytes())
    action = data.draw(st.sampled_from(['truncate', 'flip', 'overwrite', 'insert']))
    pos = data.draw(st.integers(0, len(raw) - 1))
    if action == 'truncate':
        raw = raw[:pos]
    elif action == 'flip':
        for p in data.draw(st.lists(st.integers(0, len(raw) - 1), min_size=1, max_size=8)):
            raw[p] ^= data.draw(st.integers(1, 255))
    elif action == 'overwrite':
        chunk = data.draw(st.binary(min_size=1, max_size=64))
        raw[pos:pos + len(chunk)] = chunk
    else:
        raw[pos:pos] = data.draw(st.binary(min_size=1, max_size=64))
    _only_value_error(bytes(raw))


_json = st.recursive(st.none() | st.booleans() | st.integers(-10**20,
                                                             10**20) | st.floats(allow_nan=False)
                     | st.text(max_size=8),
                     lambda inner: st.lists(inner,
                                            max_size=4) | st.dictionaries(st.text(max_size=6),
                                                                          inner, max_size=4),
                     max_leaves=10)
_arrays = hnp.arrays(dtype=st.sampled_from([np.float64, np.float32, np.int64, np.uint8, np.bool_]),
                     shape=hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=5),
                     elements=None)


@settings(max_examples=400, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(st.data())
def test_load_on_random_headers_and_arrays_raises_only_value_error(good, data):
    content, header = _content(good)
    for key in data.draw(st.lists(st.sampled_from(sorted(header)), max_size=4, unique=True)):
        header[key] = data.draw(_json)
    for section in ('params', 'fit', 'training'):
        if isinstance(header.get(section), dict) and data.draw(st.booleans()):
            header[section] = dict(header[section], **data.draw(st.dictionaries(
                st.sampled_from(['n_iter', 'converged', 'lower_bound', 'n_samples',
                                 'n_demonstrations', 'reg_covar',
                                 'max_iter', 'tol', 'init', 'n_init', 'random_state', 't_max']),
                                 _json, max_size=3)))
    for name in data.draw(st.lists(st.sampled_from(['priors', 'means', 'covariances',
                                                    'log_likelihood_trace']),
                                   max_size=3, unique=True)):
        arr = data.draw(_arrays)
        content[name] = arr
        if data.draw(st.booleans()) and isinstance(header.get('arrays'), dict):
            header['arrays'] = dict(header['arrays'], **{name: list(arr.shape)})
    _only_value_error(_npz_bytes(content, header))


def test_a_compressed_file_is_refused_by_its_expanded_size_before_decompression(good):
    content, header = _content(good)
    data = _bomb_bytes(content, header, MAX_FILE_BYTES // 8 + 1)
    assert len(data) < MAX_FILE_BYTES // 100
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        assert sum(i.file_size for i in z.infolist()) > MAX_FILE_BYTES
    with pytest.raises(ValueError, match=r'expands to \d+ bytes'):
        TPGMM.load(data)
