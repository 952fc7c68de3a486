"""The core uses numpy's public API only: a changed private signature in a numpy release must
not break ``import tp_gmm_core`` (issue 22: ``_linalg`` called ``numpy.linalg._umath_linalg``
and ``numpy._core.umath`` internals, guarded only against ImportError and AttributeError)."""
from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from tp_gmm_core._linalg import fast_inv, solve_into

CORE = Path(__file__).resolve().parents[2] / 'ros_ws/src/tp_gmm_core/tp_gmm_core'


def _private(name: str) -> bool:
    return any(part.startswith('_') and not part.startswith('__') for part in name.split('.'))


def _numpy_internals(tree: ast.AST) -> list[int]:
    """Lines importing or using a private name of numpy (``np._x``, ``numpy.linalg._y``)."""
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or '').split('.')[0] == 'numpy':
            if _private(node.module) or any(_private(a.name) for a in node.names):
                lines.append(node.lineno)
        elif isinstance(node, ast.Import):
            lines += [node.lineno for a in node.names
                      if a.name.split('.')[0] == 'numpy' and _private(a.name)]
        elif isinstance(node, ast.Attribute) and _private(node.attr):
            root = node.value
            while isinstance(root, ast.Attribute):
                root = root.value
            if isinstance(root, ast.Name) and root.id in ('np', 'numpy'):
                lines.append(node.lineno)
    return lines


def test_no_module_of_the_core_reaches_into_numpy_internals():
    hits = [f'{path.name}:{line}' for path in sorted(CORE.rglob('*.py'))
            for line in _numpy_internals(ast.parse(path.read_text()))]
    assert not hits, hits


def test_the_hot_path_helpers_match_numpy():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 4, 4)) + 4 * np.eye(4)
    b = rng.normal(size=(6, 4, 2))
    np.testing.assert_allclose(fast_inv(a), np.linalg.inv(a), rtol=1e-12)
    out = np.empty_like(b)
    solve_into(a, b, out)
    np.testing.assert_allclose(out, np.linalg.solve(a, b), rtol=1e-12)
    singular = a.copy()
    singular[2] = 0.0
    assert np.isnan(fast_inv(singular)).any()          # NaN for the caller's finite check
