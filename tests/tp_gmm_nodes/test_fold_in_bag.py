"""A bag folded into the trained model (tp_gmm_nodes.training.fold_in_bag) from real bags."""
from __future__ import annotations

import numpy as np
import pytest

from tp_gmm_core import load_model, read_header
from tp_gmm_nodes.training import TrainingConfig, TrainingError, fold_in_bag, train

from synthetic_bags import make_demos, write_demo_bag


@pytest.fixture(scope='module')
def demos():
    return make_demos(5, seed=7, duration=4.0, rate=100.0)


@pytest.fixture
def root(tmp_path, demos):
    """data_root with bags/ holding 4 demonstrations and new/ one more."""
    for i, d in enumerate(demos[:4]):
        write_demo_bag(tmp_path / 'bags' / f'demo_{i + 1:03d}', d)
    write_demo_bag(tmp_path / 'new' / 'demo_005', demos[4])
    return tmp_path


def _cfg(root, **kw):
    return TrainingConfig(data_root=str(root), n_components=5, resample_rate=25.0, **kw)


def test_a_bag_is_folded_into_the_model_and_the_answer_says_how_it_changed(root):
    trained = train(_cfg(root))
    before = trained.path.read_bytes()
    result = fold_in_bag(_cfg(root, fold_in_bag='new/demo_005'))
    assert result.path == trained.path and result.path.read_bytes() == result.model_bytes
    assert result.model_bytes != before
    msg = result.message
    assert msg.startswith('folded new/demo_005 into TPGMM K=5: log-likelihood '), msg
    assert 'largest change of a component mean' in msg and '(component ' in msg
    assert '5 demonstrations, 505 datapoints; model written to models/tp_gmm_model.npz' in msg
    training = read_header(result.path)['training']
    assert training['bags'] == [f'bags/demo_{i:03d}' for i in range(1, 5)] + ['new/demo_005']
    assert training['lengths'] == [101] * 5
    model, served = load_model(result.path), trained.model
    assert model.dims[0] == 5 and not np.allclose(model.means_, served.means_)
    # Folding the same bag again is refused; the file stays.
    with pytest.raises(TrainingError, match='new/demo_005 is already one of the model'):
        fold_in_bag(_cfg(root, fold_in_bag='new/demo_005'))
    assert result.path.read_bytes() == result.model_bytes


def test_what_cannot_be_folded_in_gets_a_reason(root):
    with pytest.raises(TrainingError, match='no model at models/tp_gmm_model.npz'):
        fold_in_bag(_cfg(root, fold_in_bag='new/demo_005'))
    train(_cfg(root))
    with pytest.raises(TrainingError, match='set fold_in_bag'):
        fold_in_bag(_cfg(root))
    with pytest.raises(TrainingError, match='fold_in_bag'):
        fold_in_bag(_cfg(root, fold_in_bag='/elsewhere/demo'))
    with pytest.raises(TrainingError, match='no_such_bag'):
        fold_in_bag(_cfg(root, fold_in_bag='new/no_such_bag'))
    (root / 'bags' / 'demo_002').rename(root / 'gone')
    with pytest.raises(TrainingError, match='a bag of the model cannot be read again'):
        fold_in_bag(_cfg(root, fold_in_bag='new/demo_005'))
