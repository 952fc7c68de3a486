"""The impedance benchmark's measurements on the real PyBullet WAM (issue 24)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bench_impedance import (
    Rig,
    compliance_where_demos_vary,
    damping_from_overshoot,
    dough_tracking,
    measure_damping,
    place_model,
    rotated,
)

pytestmark = pytest.mark.sim


def test_damping_from_overshoot_inverts_the_second_order_formula():
    for zeta in (0.1, 0.3, 0.6, 0.9):
        overshoot = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
        assert damping_from_overshoot(overshoot) == pytest.approx(zeta)
    assert damping_from_overshoot(0.0) == math.inf


def test_the_commanded_damping_ratio_is_what_the_arm_does():
    # Sized from the 3x3 translational apparent mass, the first controller gave about 0.67
    # for 1 commanded; here each 6-D mode's overshoot is the commanded ratio's.
    K, _ = rotated([200.0, 800.0, 1500.0])
    Kr, _ = rotated([10.0, 25.0, 40.0], seed=4)
    rig = Rig()
    try:
        rows = measure_damping(rig, K, Kr, 0.4)
    finally:
        rig.close()
    measured = np.array([r['measured'] for r in rows])
    print('damping ratio per mode:', measured.round(3))
    np.testing.assert_allclose(measured, 0.4, rtol=0.1)


def test_the_tool_is_more_compliant_where_the_demonstrations_vary():
    model, situation = place_model(seed=5, n_demos=5)
    out = compliance_where_demos_vary(model, situation)
    print({k: out[k] for k in ('agree', 'vary', 'translation_ratio', 'rotation_ratio')})
    agree, vary = out['agree'], out['vary']
    # The same push along x, y and z: on the whole the tool gives way more where the
    # demonstrations vary (per axis it depends on the principal axes of each phase).
    assert sum(vary['deflection_mm']) > 1.5 * sum(agree['deflection_mm'])
    assert max(out['translation_ratio']) > 2.0
    assert sum(vary['rotation_deg']) >= 0.99 * sum(agree['rotation_deg'])
    assert min(agree['stiffness_eigenvalues']) > min(vary['stiffness_eigenvalues'])


@pytest.mark.slow
def test_a_dough_model_is_reproduced_without_a_refused_command():
    # The reproducer clips the stiffness to 2000 N/m, the driver's bound: every command of a
    # reproduction must be accepted (rounding once made the driver refuse thousands).
    from tp_gmm_core import TPGMM
    from tp_gmm_core.tasks import Dough, dataset_from_demos, dough_rolling_demo
    rng = np.random.default_rng(2)
    demos = [dough_rolling_demo(Dough(0.55 + 0.04 * i, -0.05 + 0.05 * i, 0.3 * i - 0.3),
                                rng=rng, rate=20.0) for i in range(3)]
    X, A, b, lengths = dataset_from_demos(demos)
    model = TPGMM(6, random_state=0).fit(X, A, b, lengths=lengths)
    model.training_metadata_ = {'t_max': float(X[:, 0].max())}
    rows = dough_tracking(model)
    print(rows)
    assert all(r['tracking_rms_mm'] < 30.0 for r in rows)
