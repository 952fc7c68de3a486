"""The simulated WAM driver with the place task's scene (``wam_sim``'s ``scene: place``).

:class:`PlaceSimulation` is :class:`~.sim.WamSimulation` (modes, commands, timeouts, teach,
hold, reset) in a world without the dough and with the fixture, the object and the target
of :mod:`.place_scene`: after every control step the virtual gripper grasps or releases the
object, teaching demonstrates the place task (:class:`~.place_teacher.PlaceTeacher`, with
the tool's orientation), and a reset also puts the object back into the fixture with the
gripper open. Thread-safe like its base (one lock).
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core.tasks.approach_place import PlaceSituation, TablePose

from .place_scene import PlaceConfig, PlaceScene
from .place_teacher import PlaceTeacher
from .scene import RobotState
from .sim import SimConfig, StepResult, Teacher, WamSimulation

__all__ = ['GRIPPER_STATES', 'PlaceSimulation']

GRIPPER_STATES = ('open', 'holding')
"""What ``/wam_sim/gripper`` says: the gripper holds the object or not."""


class PlaceSimulation(WamSimulation):
    """The driver core in the place scene (module doc).

    Parameters
    ----------
    config : SimConfig, optional
        As for :class:`~.sim.WamSimulation` (its ``home`` is the place scene's, e.g.
        :data:`~.place_scene.PLACE_HOME`; its dough is not put in the world).
    place : PlaceConfig, optional
        The fixture, object and target.
    log : callable, optional
        Receives ``(level, message)``: also every grasp and release.
    """

    def __init__(self, config: SimConfig | None = None, place: PlaceConfig | None = None,
                 log: Callable[[str, str], None] | None = None) -> None:
        super().__init__(config, log)
        with self._lock:
            self.scene.remove_dough()
            self.place = PlaceScene(self.scene, place)
            self._gripper_changes: deque[str] = deque([self.gripper_state])
            self._last_tool: NDArray[np.float64] | None = None

    # --- the task ------------------------------------------------------------------------
    def _new_teacher(self, state: RobotState, duration: float) -> Teacher:
        cfg = self.config
        return PlaceTeacher(self.place.situation, state.position, state.quaternion, self._rng,
                            duration=duration, rate=cfg.control_rate, gains=cfg.teacher,
                            variability=cfg.teach_variability,
                            payload=lambda: self.place.payload)

    def step(self) -> StepResult:
        """A control step of the base, then the gripper's grasp or release."""
        with self._lock:
            result = super().step()
            # The tool point measured by this step, its velocity from the previous step's
            # (a second state query per step would cost a fifth of a step).
            last, self._last_tool = self._last_tool, result.position
            velocity = (result.position - last) / self.dt if last is not None else np.zeros(3)
            for text in self.place.update(result.position, velocity):
                self._log('info', text)
                self._gripper_changes.append(self.gripper_state)
            return result

    def reset(self) -> None:
        """Gripper open, robot home at rest in mode ``hold``, the object back in the fixture."""
        with self._lock:
            was_holding = self.place.holding
            self.place.release()
            super().reset()
            self.place.reset()
            self._last_tool = None
            if was_holding:
                self._gripper_changes.append(self.gripper_state)

    # --- inputs and state (thread-safe) ----------------------------------------------------
    def set_fixture(self, pose: TablePose) -> None:
        """Move the fixture (and the object into it unless it is held)."""
        with self._lock:
            self.place.set_fixture(pose)

    def set_target(self, pose: TablePose) -> None:
        """Move the target."""
        with self._lock:
            self.place.set_target(pose)

    @property
    def situation(self) -> PlaceSituation:
        """The fixture's frame (the task's object frame) and the target's, now."""
        with self._lock:
            return self.place.situation

    def object_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The object's centre (3,) and orientation ``(x, y, z, w)`` (4,), ``wam_base``."""
        with self._lock:
            return self.place.object_pose()

    @property
    def gripper_state(self) -> str:
        """``'holding'`` or ``'open'``."""
        return GRIPPER_STATES[int(self.place.holding)]

    def pop_gripper_changes(self) -> list[str]:
        """Gripper states entered since the last call (the first call: the initial one)."""
        with self._lock:
            out = list(self._gripper_changes)
            self._gripper_changes.clear()
            return out
