"""tp_gmm_runtime: what every node of the suite shares, the nodes and the simulated driver alike.

* :mod:`.config`: the one parameter idiom (each parameter declared once: type, default,
  description, validation; ``--help``, the docs' tables and the run-time checks come from it);
* :mod:`.node_runtime`: :func:`~.node_runtime.run_node` (the ``main`` of every node: arguments,
  Fast DDS profile, executor, signals, a clean stop) and :class:`~.node_runtime.ConfiguredNode`;
* :mod:`.dds_profile`: the suite's Fast DDS profile (``config/fastdds_services.xml``);
* :mod:`.qos`: the QoS profiles, defined once;
* :mod:`.messages`: the message layouts of ``docs/interfaces.md`` (products, impedance
  commands, steering, markers) between numpy arrays and standard ROS messages;
* :mod:`.queued`: the suite's one use of rclpy internals (messages queued on a subscription,
  taken now), with its fallback.

It imports the core's maths (``tp_gmm_core``) and ROS, nothing of the nodes or the simulator.
"""
from __future__ import annotations

__version__ = '0.1.0'
