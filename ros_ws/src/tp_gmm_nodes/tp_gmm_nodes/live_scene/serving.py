"""Where the scene goes: the Foxglove server and the mcap file (:class:`SceneSinks`), and the
lines that say where to look."""
from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import quote

from .. import scene
from .inputs import _SERVING, FOXGLOVE_APP

__all__ = [
    'app_url',
    'live_view_line',
    'open_hint',
    'parse_serving_url',
    'SceneSinks',
    'serving_line',
]


def app_url(host: str, port: int) -> str:
    """The Foxglove app's address that opens the view at ``ws://host:port`` as a data source."""
    shown = '127.0.0.1' if host in ('0.0.0.0', '') else host
    return (f'{FOXGLOVE_APP}?ds=foxglove-websocket&ds.url='
            f'{quote(f"ws://{shown}:{port}", safe="")}')


def serving_line(host: str, port: int) -> str:
    """The log line that says where the view is (:func:`parse_serving_url` reads it back)."""
    shown = '127.0.0.1' if host in ('0.0.0.0', '') else host
    return (f'{_SERVING}ws://{shown}:{port} - open {app_url(host, port)} (Foxglove), or in '
            f'Lichtblick: Open connection > Foxglove WebSocket > ws://{shown}:{port}; layout: '
            'docs/foxglove_layout.json')


def parse_serving_url(text: str) -> str | None:
    """The ``ws://`` address of the last serving line in a node's output, else None."""
    found = None
    for line in text.splitlines():
        if _SERVING in line:
            found = line.split(_SERVING, 1)[1].split()[0]
    return found


def live_view_line(process: Any, timeout: float = 30.0) -> str:
    """What an operator prints about the live view it started (a ``NodeProcess``, or None when
    it started none), from the node's output; waits up to ``timeout`` s for the line (a
    loaded machine starts it slowly)."""
    if process is None:
        return 'live view: none started (attached to nodes started elsewhere)'
    process.wait_for_output(_SERVING, timeout)
    for line in reversed(process.output().splitlines()):
        if _SERVING in line:
            return 'live view of this run: ' + line.split(_SERVING, 1)[1]
    return f'live view: not serving after {timeout:.0f} s (see the live_view log)'


def open_hint(mcap: Path | None, shown: str) -> str:
    """What a run prints about its scene: the mcap written and how to open the live view."""
    head = (f'scene -> {shown} (open it in Foxglove or Lichtblick with the layout '
            'docs/foxglove_layout.json)' if mcap is not None and mcap.exists()
            else 'scene: no mcap written (see the live_view log)')
    return (f'{head}; live view of a running robot: python -m tp_gmm_nodes.live_view, then open '
            f'{app_url("127.0.0.1", 8765)}')


class _Listener:
    """The server's callbacks (SDK threads): a subscription marks the channel to send again."""

    def __init__(self, on_subscribe: Callable[[str], None]) -> None:
        self._on_subscribe = on_subscribe
        self.clients: set[int] = set()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.clients.add(int(client.id))
        self._on_subscribe(str(channel.topic))

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        pass


class SceneSinks:
    """The WebSocket server and the optional mcap file, with a channel per view channel.

    Parameters
    ----------
    host, port : str, int
        Where the server listens; a port that cannot be bound falls back to a free one
        (:attr:`fallback` says why).
    backlog : int
        Messages queued per client before the oldest are dropped (the SDK's
        ``message_backlog_size``).
    mcap_path : path, optional
        Also record into this file: written to a temporary file next to it and renamed on
        :meth:`close` (a reader never sees half a file).
    on_subscribe : callable, optional
        Called with a channel key when a client subscribes to it.
    """

    def __init__(self, host: str, port: int, *, backlog: int = 256,
                 mcap_path: Path | None = None,
                 on_subscribe: Callable[[str], None] | None = None) -> None:
        import foxglove
        self.context = foxglove.Context()
        by_topic = {spec.topic: key for key, spec in scene.CHANNELS.items()}
        self.listener = _Listener(lambda topic: on_subscribe and by_topic.get(topic)
                                  and on_subscribe(by_topic[topic]))
        self.fallback = ''
        self.server = self._start(host, port, backlog)
        self.host, self.port = host, int(self.server.port)
        self.mcap_path = mcap_path
        self._mcap, self._partial = self._open_mcap(mcap_path) if mcap_path else (None, None)
        self.channels = {key: self._channel(spec) for key, spec in scene.CHANNELS.items()}

    def _start(self, host: str, port: int, backlog: int) -> Any:
        import foxglove
        kwargs = dict(name='tp_gmm live view', host=host, context=self.context,
                      server_listener=self.listener, message_backlog_size=backlog)
        try:
            return foxglove.start_server(port=port, **kwargs)
        except Exception as exc:        # the SDK raises RuntimeError subclasses (port in use)
            if port == 0:
                raise
            self.fallback = f'port {port} unavailable ({exc}); serving on a free port instead'
            return foxglove.start_server(port=0, **kwargs)

    def _open_mcap(self, path: Path) -> tuple[Any, Path]:
        import foxglove
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f'.{path.name}.', suffix='.tmp', dir=path.parent)
        os.close(fd)
        partial = Path(name)
        return foxglove.open_mcap(partial, allow_overwrite=True, context=self.context), partial

    def _channel(self, spec: scene.ChannelSpec) -> Any:
        import foxglove
        from foxglove import channels
        kinds = {'scene': channels.SceneUpdateChannel,
                 'transforms': channels.FrameTransformsChannel,
                 'pose': channels.PoseInFrameChannel, 'log': channels.LogChannel}
        if spec.kind == 'json':
            schema = scene.TRACKING_SCHEMA if spec.topic.endswith('tracking') else {
                'type': 'object', 'title': 'tp_gmm_view.Stats'}
            return foxglove.Channel(spec.topic, schema=schema, context=self.context)
        return kinds[spec.kind](spec.topic, context=self.context)

    @property
    def active(self) -> bool:
        """Whether anyone takes the scene (a subscribed client or the mcap file)."""
        return self._mcap is not None or any(c.has_sinks() for c in self.channels.values())

    def log(self, key: str, message: Any, log_time_ns: int) -> None:
        self.channels[key].log(message, log_time=log_time_ns)

    def close(self) -> Path | None:
        """Stop the server, finish the mcap file and move it into place (returned)."""
        self.server.stop()
        if self._mcap is None or self._partial is None or self.mcap_path is None:
            return None
        self._mcap.close()
        self._mcap = None
        os.chmod(self._partial, 0o644)      # mkstemp made it private; an mcap is to be shared
        os.replace(self._partial, self.mcap_path)
        return self.mcap_path
