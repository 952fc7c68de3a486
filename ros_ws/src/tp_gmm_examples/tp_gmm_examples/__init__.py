"""tp_gmm_examples: the applications of the suite, above the libraries they show.

* :mod:`.demo_pipeline` (``make demo``) and :mod:`.demo_report`: the dough demo's operator, its
  metrics and figures;
* :mod:`.example_place` (``make example-place``), :mod:`.example_place_sim`,
  :mod:`.example_place_report`: the worked example of a new task on the simulated WAM;
* :mod:`.node_operator`: what both operators share (the domain, waits, service calls, steps);
* :mod:`.dough_rolling`: the core library alone, no ROS.

Nothing in ``tp_gmm_core``, ``tp_gmm_runtime``, ``tp_gmm_nodes`` or ``wam_sim_bridge`` imports
this package; the benchmarks live in ``benchmarks/`` at the repository's top.
"""
from __future__ import annotations

__version__ = '0.1.0'
