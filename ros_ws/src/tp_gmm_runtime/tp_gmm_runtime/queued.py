"""Messages already queued on a subscription, taken now: the suite's one use of rclpy internals.

rclpy's executor takes one message per subscription per round, so when a service request is
served, messages received before it may still be queued (the recorder's start and stop must
take them: on stop they belong in the bag). rclpy has no public call for that; its executor
uses ``Subscription.handle.take_message(msg_type, raw)``, and so does :func:`take_queued`,
here only. Should that private call change (any exception from it), :func:`take_queued`
returns what it took so far and says why in :attr:`Taken.fallback`: the public path, the
executor delivering the rest to the subscription's callback, then carries the messages
(the recorder logs it once: messages queued at a stop then arrive after it and are counted as
outside any bag instead of being written into it).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

__all__ = ['Taken', 'take_queued']

_LIMIT = 100_000
"""At most this many messages per call (a publisher faster than the take would loop for ever)."""


class Taken(NamedTuple):
    """What :func:`take_queued` took: ``(message, info)`` pairs as the executor passes them to
    a callback (the message serialized for a raw subscription; ``info`` the dict with
    ``source_timestamp`` and ``received_timestamp``, ns) and, if the private call failed,
    its one-line reason (None otherwise)."""

    messages: list[Any]
    fallback: str | None


def _private_take(subscription: Any) -> Any:
    with subscription.handle:
        return subscription.handle.take_message(subscription.msg_type, subscription.raw)


def take_queued(subscription: Any, *,
                take: Callable[[Any], Any] = _private_take) -> Taken:
    """Take every message queued on ``subscription`` (an rclpy ``Subscription``) now.

    ``take`` is the private call (a parameter so that the fallback is tested); it returns
    ``(message, info)`` or None when the queue is empty.
    """
    messages: list[Any] = []
    for _ in range(_LIMIT):
        try:
            item = take(subscription)
        except Exception as exc:      # any change of the private API: the public path
            return Taken(messages, f'rclpy take failed ({type(exc).__name__}: {exc}); queued '
                                   'messages are left to the executor')
        if item is None:
            break
        messages.append((item[0], item[1]))
    return Taken(messages, None)
