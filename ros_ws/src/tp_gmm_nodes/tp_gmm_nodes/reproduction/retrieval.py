"""The configured retrieval of the served model and the Eq. 5 products of a frame set."""
from __future__ import annotations

from typing import Any

from tp_gmm_core.retrieval import Retriever

from .config import ReproducerConfig
from .frames import FrameSet

__all__ = ['frame_products', 'make_retriever']


def frame_products(retriever: Retriever, frames: FrameSet) -> Any:
    """``retriever.products(frames.A, frames.b)`` (frames validated on arrival), once per set.

    The node publishes the products of every new frame set, and the control tick and the
    visualisation retrieve from the same products (so that what is commanded is computed
    from what is published): for a pose model each product is a Gauss-Newton solve, so the
    first caller computes it and keeps it in ``frames.products`` for the others (any thread:
    two callers racing both compute the same result). None for a model without products.
    """
    memo = frames.products
    model = retriever.model
    if memo is None:
        return retriever.products(frames.A, frames.b, validate=False)
    kept = memo.get(id(model))      # the model is kept with its products: its id stays its own
    if kept is not None:
        return kept[1]
    mix = retriever.products(frames.A, frames.b, validate=False)
    memo[id(model)] = (model, mix)
    return mix


def make_retriever(model: Any, config: ReproducerConfig, *,
                   duration: float | None = None) -> Retriever:
    """The configured retrieval of ``model`` (:meth:`~ReproducerConfig.retriever_options`;
    ``duration``: the movement's, in s); one per movement and thread (a plan keeps state).

    Raises
    ------
    ValueError
        If the model does not serve the configured retrieval.
    """
    return model.retriever(config.retrieval,
                           **config.retriever_options(config.retrieval, duration))
