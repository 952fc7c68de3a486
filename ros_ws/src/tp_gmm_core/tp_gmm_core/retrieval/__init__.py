"""How a movement is retrieved from a fitted model: one protocol, several methods.

* :mod:`.base`: the :class:`Retriever` protocol and what models offer (:data:`CAPABILITIES`);
* :mod:`.trajectory`: :class:`Trajectory` (what every retrieval returns), :class:`RobotState`;
* :mod:`.gmr`: GMR on time: ``'product-gmr'`` (the paper), ``'gmr-product'`` (TP-GMR),
  ``'model'`` (a baseline's own);
* :mod:`.lqt`: ``'lqt'``, linear quadratic tracking of a GMR retrieval with the attractor's
  dynamics and speed bound (the default the nodes serve).

``model.retriever(method, **options)`` makes the retriever of a method; ``model.retrievals``
lists the methods a model serves, its default first.
"""
from __future__ import annotations

from .base import CAPABILITIES, Retriever, check_method, check_times
from .gmr import (
    GMRProduct,
    ModelGMR,
    ProductGMR,
    check_time_decoupled,
    frame_runs,
    gmr_then_product,
)
from .lqt import LQTRetriever, Plan
from .trajectory import RobotState, Trajectory

__all__ = ['CAPABILITIES', 'GMRProduct', 'LQTRetriever', 'METHODS', 'ModelGMR', 'Plan',
           'ProductGMR', 'GMR_METHODS',
           'Retriever', 'SERVED_METHOD', 'RobotState', 'Trajectory', 'check_method',
           'check_time_decoupled', 'check_times', 'frame_runs', 'gmr_then_product',
           'make_retriever']

SERVED_METHOD = 'lqt'
"""The retrieval the nodes serve by default (every model's first ``retrievals`` entry):
optimal-control retrieval, measured by ``make bench-place`` and ``make bench-paper`` (README)."""
GMR_METHODS = ('product-gmr', 'gmr-product')
"""TP-GMM's two GMR retrievals (the paper's order first)."""

METHODS: dict[str, type[Retriever]] = {cls.method: cls for cls in
                                        (LQTRetriever, ProductGMR, GMRProduct, ModelGMR)}
"""Every retrieval method by name."""


def make_retriever(model, method: str | None = None, **options) -> Retriever:
    """The retriever of ``method`` (None: the model's default) for a fitted ``model``;
    ``options`` are the retriever's keywords. ValueError on a method the model does not
    serve or a bad option."""
    name = check_method(model, method)
    try:
        return METHODS[name](model, **options)
    except TypeError as exc:
        raise ValueError(f'retrieval {name!r}: {exc}') from None
