"""The live view's logic: its parameters, bounded inputs, scene state and Foxglove sinks.

By concern, each module importing only those before it:
:mod:`.inputs`, :mod:`.state`, :mod:`.serving`.

No rclpy here (message classes only), so all of it is tested without DDS:

* :class:`LiveViewConfig`: the ``live_view`` node's parameters;
* :class:`Inbox`: what the subscriptions hand over, bounded: the latest message per input
  (an older one not yet taken is dropped and counted) and a bounded queue of tool samples
  for the path behind;
* :class:`SceneState`: the inputs decoded into the current scene (frames, products, path,
  command, tool, joints, object, demonstrations, the movement clock) and the messages of
  :mod:`tp_gmm_nodes.scene` that changed since the last update;
* :class:`SceneSinks`: the Foxglove SDK's WebSocket server and optional mcap file on one
  context, a channel per entry of :data:`tp_gmm_nodes.scene.CHANNELS`.

The node (:mod:`tp_gmm_nodes.live_view`) only subscribes, fills the inbox from its
callbacks (no work there) and runs :meth:`SceneState.update` in a thread of its own at
``rate``; a slow or vanished client costs the robot nothing: the SDK queues at most
``message_backlog`` messages per client and drops the oldest.
"""
from __future__ import annotations

from .inputs import FOXGLOVE_APP, Inbox, LiveViewConfig, demonstration_paths
from .serving import (
    SceneSinks,
    app_url,
    live_view_line,
    open_hint,
    parse_serving_url,
    serving_line,
)
from .state import SceneState

__all__ = [
    'FOXGLOVE_APP',
    'Inbox',
    'LiveViewConfig',
    'SceneSinks',
    'SceneState',
    'app_url',
    'demonstration_paths',
    'live_view_line',
    'open_hint',
    'parse_serving_url',
    'serving_line',
]
