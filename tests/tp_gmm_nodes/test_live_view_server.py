"""The live view's server without ROS: a real WebSocket client speaking Foxglove's protocol gets
the scene as logged, and a client that stops reading costs the others (and the logging) nothing:
its queue is bounded and drops."""
from __future__ import annotations

import asyncio
import json
import threading

import numpy as np

from tp_gmm_nodes import foxglove_client, scene
from tp_gmm_nodes.live_scene import SceneSinks

N_UPDATES = 300
POINTS = 4000            # a ~100 kB path per update: 30 MB in all, more than socket buffers hold


def _path(i):
    pts = np.column_stack([np.linspace(0, 1, POINTS), np.full(POINTS, float(i)),
                           np.zeros(POINTS)])
    return scene.scene_update([scene.path_lines(pts, None, frame_id='wam_base', stamp=float(i))])


async def _stalled(url, subscribed: threading.Event, release: threading.Event) -> int:
    """Connect, subscribe to everything, then read nothing until released; returns how many
    path messages arrived in the end (a dropped client gets none after the drop)."""
    import websockets
    got = 0
    async with websockets.connect(url, subprotocols=[foxglove_client.SUBPROTOCOL],
                                  max_size=None, max_queue=1) as ws:
        while True:
            msg = json.loads(await ws.recv())
            if msg['op'] == 'advertise':
                subs = [{'id': i + 1, 'channelId': c['id']} for i, c in enumerate(msg['channels'])]
                await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
                break
        subscribed.set()
        while not release.is_set():
            await asyncio.sleep(0.05)
        try:
            while True:
                frame = await asyncio.wait_for(ws.recv(), timeout=5)
                got += isinstance(frame, bytes)
        except (asyncio.TimeoutError, websockets.ConnectionClosed):
            return got


def test_a_stalled_client_drops_and_the_others_get_everything_up_to_the_last():
    sinks = SceneSinks('127.0.0.1', 0, backlog=16)
    url = f'ws://127.0.0.1:{sinks.port}'
    subscribed, release, result = threading.Event(), threading.Event(), {}
    stalled = threading.Thread(target=lambda: result.update(
        stalled=asyncio.run(_stalled(url, subscribed, release))), daemon=True)
    stalled.start()
    assert subscribed.wait(60)
    fast: dict = {}

    def reader():
        fast.update(foxglove_client.collect(
            url, topics=[scene.CHANNELS['path'].topic], seconds=240,
            until=lambda r: any(m.message.entities[0].timestamp.seconds == N_UPDATES - 1
                                for m in r.get(scene.CHANNELS['path'].topic, [])[-1:])))

    fast_thread = threading.Thread(target=reader, daemon=True)
    fast_thread.start()
    try:
        assert _wait_subscribed(sinks)
        for i in range(N_UPDATES):            # every call returns: nothing waits for a client
            sinks.log('path', _path(i), i)
        fast_thread.join(240)
        got = fast.get(scene.CHANNELS['path'].topic, [])
        assert got and got[-1].message.entities[0].timestamp.seconds == N_UPDATES - 1
        release.set()
        stalled.join(60)
        assert result['stalled'] < N_UPDATES       # its bounded queue dropped (or it was cut off)
    finally:
        release.set()
        sinks.close()


def _wait_subscribed(sinks, timeout=60.0):
    import time
    deadline = time.monotonic() + timeout
    while len(sinks.listener.clients) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    return len(sinks.listener.clients) >= 2
