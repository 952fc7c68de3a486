"""Tasks of the benchmarks and examples: demonstrations, task frames and situations.

* :mod:`tp_gmm_core.tasks.dough`: the paper's task, rolling out a pizza dough (Section IV),
  with P = 2 frames (robot base, dough). Its names are re-exported here, so
  ``from tp_gmm_core.tasks import Dough`` keeps working; its situations (the demonstrated area,
  the doughs drawn inside and outside it) are :mod:`tp_gmm_core.tasks.dough_situations`.
* :mod:`tp_gmm_core.tasks.approach_place`: approach an object, pick it and place it on a
  target, with P = 3 frames (robot base, object, target) and the tool orientation set by
  them (datapoints ``[t, x, y, z, qx, qy, qz, qw]`` for :class:`tp_gmm_core.PoseTPGMM`).
  Its names (``PlaceSituation``, ``approach_place_demo``, ``place_*``, ...) are re-exported
  here too; none of them clashes with a dough name.
* :mod:`tp_gmm_core.tasks._worktop`: :class:`WorktopFrame`, the frame on the worktop (x, y,
  yaw about the vertical) that a dough and a :class:`TablePose` both are.
"""
from __future__ import annotations

from .approach_place import *  # noqa: F403
from .approach_place import __all__ as _place_all
from .dough import *  # noqa: F403 - the dough task is the package's default namespace
from .dough import __all__ as _dough_all
from .dough_situations import *  # noqa: F403
from .dough_situations import __all__ as _situations_all

__all__ = list(_dough_all) + list(_situations_all) + list(_place_all)
