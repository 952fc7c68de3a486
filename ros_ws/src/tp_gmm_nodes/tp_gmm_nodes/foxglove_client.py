"""A minimal client of Foxglove's WebSocket protocol: connect, subscribe, decode (no ROS).

What the Foxglove app does when it opens a live view, without a browser: it connects with the
subprotocol the SDK's server speaks (:data:`SUBPROTOCOL`; the SDK renamed the protocol's
``foxglove.websocket.v1`` and refuses the old name, the messages are the same), takes the
channels the server advertises, subscribes to them, and decodes each binary *message data*
frame (opcode 1, subscription id, receive time, payload) with the channel's own schema:
protobuf from the advertised ``FileDescriptorSet``, JSON as JSON. The tests and the
benchmark use it as the client; on a robot it checks that a live view serves::

    python -m tp_gmm_nodes.foxglove_client ws://127.0.0.1:8765 --seconds 5

needs ``websockets`` (and ``protobuf`` to decode), both pinned in ``requirements.txt``.
"""
from __future__ import annotations

import argparse
import asyncio
import base64
import json
import signal
import struct
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

__all__ = ['SUBPROTOCOL', 'Advertised', 'Received', 'collect', 'decoder', 'main',
           'message_data', 'protobuf_class']

SUBPROTOCOL = 'foxglove.sdk.v1'
_MESSAGE_DATA = 1
_HEADER = struct.Struct('<BIQ')     # opcode, subscription id, receive time (ns)


class Advertised(NamedTuple):
    """A channel the server advertised."""

    id: int
    topic: str
    encoding: str
    schema_name: str
    schema: bytes
    schema_encoding: str


def _advertised(c: dict[str, Any]) -> Advertised:
    encoding = str(c.get('encoding', ''))
    text = str(c.get('schema', ''))
    schema_encoding = str(c.get('schemaEncoding') or encoding)
    data = base64.b64decode(text) if schema_encoding == 'protobuf' else text.encode()
    return Advertised(int(c['id']), str(c['topic']), encoding, str(c.get('schemaName', '')),
                      data, schema_encoding)


def protobuf_class(schema_name: str, schema: bytes) -> Any:
    """The protobuf message class ``schema_name`` of a serialized ``FileDescriptorSet``."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    files = descriptor_pb2.FileDescriptorSet.FromString(schema)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decoder(encoding: str, schema_name: str, schema: bytes) -> Callable[[bytes], Any]:
    """``payload -> message`` for a channel: protobuf messages, JSON objects (dicts)."""
    if encoding == 'protobuf':
        cls = protobuf_class(schema_name, schema)
        return cls.FromString
    if encoding == 'json':
        return lambda payload: json.loads(payload)
    raise ValueError(f'cannot decode encoding {encoding!r} (protobuf and json only)')


def message_data(frame: bytes) -> tuple[int, int, bytes]:
    """``(subscription id, receive time ns, payload)`` of a binary message data frame."""
    if len(frame) < _HEADER.size or frame[0] != _MESSAGE_DATA:
        raise ValueError(f'not a message data frame (opcode {frame[:1].hex() or "none"})')
    _, sub, stamp = _HEADER.unpack_from(frame)
    return sub, stamp, bytes(frame[_HEADER.size:])


class Received(NamedTuple):
    receive_ns: int
    message: Any


@dataclass
class _Session:
    topics: set[str] | None
    decode: bool
    channels: dict[int, Advertised] = field(default_factory=dict)
    subscriptions: dict[int, Advertised] = field(default_factory=dict)
    decoders: dict[int, Callable[[bytes], Any]] = field(default_factory=dict)
    received: dict[str, list[Received]] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    bytes: int = 0

    def advertise(self, channels: Iterable[dict[str, Any]]) -> list[dict[str, int]]:
        """Subscriptions to send for newly advertised channels (all, or those of ``topics``)."""
        out = []
        for c in channels:
            ch = _advertised(c)
            self.channels[ch.id] = ch
            if self.topics is None or ch.topic in self.topics:
                sub = len(self.subscriptions) + 1
                self.subscriptions[sub] = ch
                out.append({'id': sub, 'channelId': ch.id})
        return out

    def data(self, frame: bytes) -> None:
        sub, stamp, payload = message_data(frame)
        ch = self.subscriptions.get(sub)
        if ch is None:
            return
        self.bytes += len(frame)
        self.counts[ch.topic] = self.counts.get(ch.topic, 0) + 1
        if not self.decode:
            return
        if sub not in self.decoders:
            self.decoders[sub] = decoder(ch.encoding, ch.schema_name, ch.schema)
        self.received.setdefault(ch.topic, []).append(Received(stamp, self.decoders[sub](payload)))


async def _run(url: str, session: _Session, until: Callable[[_Session], bool],
               seconds: float, stop: asyncio.Event | None) -> None:
    import websockets
    deadline = time.monotonic() + seconds
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None,
                                  open_timeout=seconds) as ws:
        while not until(session) and (stop is None or not stop.is_set()):
            left = deadline - time.monotonic()
            if left <= 0:
                return
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=min(left, 0.5))
            except asyncio.TimeoutError:
                continue
            if isinstance(frame, bytes):
                session.data(frame)
                continue
            msg = json.loads(frame)
            if msg.get('op') == 'advertise':
                subs = session.advertise(msg.get('channels', []))
                if subs:
                    await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))


def collect(url: str, *, topics: Iterable[str] | None = None, seconds: float = 30.0,
            until: Callable[[dict[str, list[Received]]], bool] | None = None,
            decode: bool = True) -> dict[str, list[Received]]:
    """Connect to ``url``, subscribe to every advertised channel (or ``topics``), and return
    the messages received per topic, decoded, once ``until(received)`` holds or after
    ``seconds`` (a deadline for a loaded machine, not a measurement)."""
    session = _Session(set(topics) if topics is not None else None, decode)
    done = (lambda s: until(s.received)) if until is not None else (lambda s: False)
    asyncio.run(_run(url, session, done, seconds, None))
    return session.received


def _serve_until_signal(url: str, seconds: float, decode: bool) -> _Session:
    session = _Session(None, decode)

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await _run(url, session, lambda s: False, seconds if seconds > 0 else 1e9, stop)

    asyncio.run(main())
    return session


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('url', help='the live view, e.g. ws://127.0.0.1:8765')
    parser.add_argument('--seconds', type=float, default=5.0,
                        help='how long to listen (0: until SIGINT/SIGTERM; default 5)')
    parser.add_argument('--no-decode', action='store_true',
                        help='count messages and bytes only (what a client costs the server)')
    args = parser.parse_args(argv)
    try:
        session = _serve_until_signal(args.url, args.seconds, not args.no_decode)
    except (OSError, asyncio.TimeoutError) as exc:
        print(f'cannot connect to {args.url}: {exc}', file=sys.stderr)
        return 1
    except Exception as exc:        # websockets' handshake errors (a server of another protocol)
        print(f'{args.url}: {type(exc).__name__}: {exc}', file=sys.stderr)
        return 1
    print(f'{len(session.subscriptions)} channels subscribed, '
          f'{sum(session.counts.values())} messages, {session.bytes} bytes received')
    for topic, n in sorted(session.counts.items()):
        print(f'  {topic}: {n}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
