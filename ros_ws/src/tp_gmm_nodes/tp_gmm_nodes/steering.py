"""Via-points and keep-out regions given to the reproducer at run time (``/reproducer/steer``).

:class:`RunTimeSteering` keeps them by name. A message
(:func:`~tp_gmm_runtime.messages.decode_steering`) adds or replaces items, removes names or clears
them; :meth:`RunTimeSteering.proposal` turns it
into the core's :class:`~tp_gmm_core.retrieval.steering.ViaPoint` and
:class:`~tp_gmm_core.retrieval.steering.KeepOutRegion` (the frame named by a configured task
frame's name, or the base frame), without changing anything; the node commits it once the
retrieval took it (:meth:`~tp_gmm_core.retrieval.LQTRetriever.try_steer`: a region around the
tool's start or an unreachable via-point is refused there, the movement unchanged).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tp_gmm_core.retrieval.steering import (
    KeepOutRegion,
    ViaPoint,
    resolve_region,
    resolve_via_point,
)
from tp_gmm_runtime.messages import SteeringRequest

__all__ = ['BASE_NAMES', 'RunTimeSteering', 'Steering']

BASE_NAMES = ('', 'base')
"""Frame names that mean the base frame (besides the configured ``base_frame``)."""

Steering = tuple[dict[str, ViaPoint], dict[str, KeepOutRegion]]
"""Via-points and regions by name."""


class RunTimeSteering:
    """The via-points and keep-out regions in force, by name.

    Parameters
    ----------
    frame_names : sequence of str
        The model's task frames in order (a via-point's ``frame`` names one of them).
    base_frame : str
        The base frame's name (also accepted: ``'base'`` and an empty or missing frame).
    """

    def __init__(self, frame_names: Sequence[str], base_frame: str) -> None:
        self.frame_names = tuple(frame_names)
        self.base_frame = base_frame
        self.vias: dict[str, ViaPoint] = {}
        self.regions: dict[str, KeepOutRegion] = {}

    @property
    def via_points(self) -> tuple[ViaPoint, ...]:
        return tuple(self.vias.values())

    @property
    def keep_out(self) -> tuple[KeepOutRegion, ...]:
        return tuple(self.regions.values())

    def proposal(self, request: SteeringRequest) -> Steering:
        """The via-points and regions after ``request`` (nothing changed here).

        Raises
        ------
        ValueError
            One line: an unknown frame or name to remove, a bad number (NaN, a negative
            radius, a non-unit quaternion...).
        """
        vias = {} if request.clear else dict(self.vias)
        regions = {} if request.clear else dict(self.regions)
        for name in request.remove:
            if vias.pop(name, None) is None and regions.pop(name, None) is None:
                raise ValueError(f'nothing named {name!r} to remove (have: '
                                 f'{", ".join([*vias, *regions]) or "none"})')
        for item in request.via_points:
            vias[item['name']] = self._via(item)
        for item in request.keep_out:
            regions[item['name']] = self._region(item)
        clash = sorted(set(vias) & set(regions))
        if clash:
            raise ValueError(f'{clash[0]!r} names both a via-point and a keep-out region')
        return vias, regions

    def commit(self, steering: Steering) -> None:
        self.vias, self.regions = dict(steering[0]), dict(steering[1])

    def describe(self) -> str:
        """One line: what is in force."""
        if not (self.vias or self.regions):
            return 'no via-points, no keep-out regions'
        parts = [f'via-point {n!r} in {self._frame_label(v.frame)}' for n, v in self.vias.items()]
        parts += [f'keep-out {n!r} in {self._frame_label(r.frame)}'
                  for n, r in self.regions.items()]
        return ', '.join(parts)

    def markers(self, A: NDArray[np.float64], b: NDArray[np.float64]
                ) -> tuple[list[tuple[Any, float]], list[tuple[Any, float, Any, Any]]]:
        """Where the via-points and regions are now in the base frame, for
        :func:`~tp_gmm_runtime.messages.steering_markers` (frames ``A`` (P, n, n), ``b``)."""
        vias = [(resolve_via_point(v, A, b)[0], v.tolerance) for v in self.vias.values()]
        regions = []
        for r in self.regions.values():
            shape = resolve_region(r, A, b, margin=0.0)
            half = None if r.half_extents is None else shape.half_extents
            regions.append((shape.centre, float(shape.radius), half, shape.axes))
        return vias, regions

    # ------------------------------------------------------------------------ parsing
    def _frame(self, item: dict[str, Any]) -> int | None:
        name = item.get('frame', '')
        if not isinstance(name, str):
            raise ValueError(f'{item["name"]!r}: frame must be a name, got {name!r}')
        if name in BASE_NAMES or name == self.base_frame:
            return None
        if name not in self.frame_names:
            raise ValueError(f'{item["name"]!r}: unknown frame {name!r} (task frames: '
                             f'{", ".join(self.frame_names)}; or the base {self.base_frame!r})')
        return self.frame_names.index(name)

    def _frame_label(self, frame: int | None) -> str:
        return self.base_frame if frame is None else self.frame_names[frame]

    def _via(self, item: dict[str, Any]) -> ViaPoint:
        try:
            extra: dict[str, Any] = {}
            if 'tolerance' in item:
                extra['tolerance'] = _number(item['tolerance'], 'tolerance')
            if 'angular_tolerance_deg' in item:
                extra['angular_tolerance'] = math.radians(
                    _number(item['angular_tolerance_deg'], 'angular_tolerance_deg'))
            return ViaPoint(_vector(item, 'position'), time=_optional(item, 'time'),
                            phase=_optional(item, 'phase'),
                            orientation=_optional_vector(item, 'orientation'),
                            frame=self._frame(item), name=item['name'], **extra)
        except (TypeError, ValueError) as exc:
            raise ValueError(_prefixed(item, 'via-point', exc)) from None

    def _region(self, item: dict[str, Any]) -> KeepOutRegion:
        try:
            return KeepOutRegion(_vector(item, 'centre'),
                                 radius=_number(item.get('radius', 0.0), 'radius'),
                                 half_extents=_optional_vector(item, 'half_extents'),
                                 orientation=_optional_vector(item, 'orientation'),
                                 frame=self._frame(item), name=item['name'],
                                 velocity=_optional_vector(item, 'velocity'))
        except (TypeError, ValueError) as exc:
            raise ValueError(_prefixed(item, 'keep-out region', exc)) from None


def _prefixed(item: dict[str, Any], kind: str, exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    prefix = f'{item["name"]!r}: '
    return text if text.startswith(prefix) else f'{kind} {item["name"]!r}: {text}'


def _number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f'{field} must be a number, got {value!r}')
    return float(value)


def _optional(item: dict[str, Any], field: str) -> float | None:
    return None if item.get(field) is None else _number(item[field], field)


def _vector(item: dict[str, Any], field: str) -> NDArray[np.float64]:
    value = item.get(field)
    if not isinstance(value, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ValueError(f'{field} must be a list of numbers, got {value!r}')
    return np.asarray(value, dtype=np.float64)


def _optional_vector(item: dict[str, Any], field: str) -> NDArray[np.float64] | None:
    return None if item.get(field) is None else _vector(item, field)
