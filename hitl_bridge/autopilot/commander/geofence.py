"""Geofence: the fence a ground station uploads (MISSION protocol, mission_type FENCE) and the
breach test the commander runs each tick, as PX4's navigator/geofence does.

Items (mavlink common.xml, MAV_CMD_NAV_FENCE_*): ``POLYGON_VERTEX_INCLUSION`` (5001) and
``POLYGON_VERTEX_EXCLUSION`` (5002) are consecutive vertices with param1 = the polygon's vertex
count (>= 3); ``CIRCLE_INCLUSION`` (5003) / ``CIRCLE_EXCLUSION`` (5004) carry the radius in
param1; ``RETURN_POINT`` (5000) is stored and sent back but not used (the stand-in returns
home). Positions are global (degE7); altitude is ignored, as in PX4's polygon and circle fences.

Semantics (PX4): the vehicle is *inside* when it is inside at least one inclusion area (if
there are any) and inside no exclusion area. Plus PX4's GF_MAX_HOR_DIST (horizontal distance
from home) and GF_MAX_VER_DIST (height above home), 0 = off.

Polygons are tested in the commander's local NE plane (metres from the origin): exact enough
for fences up to tens of kilometres, where the flat-Earth error of a vertex stays below a
metre. The point-in-polygon test is matplotlib's ``Path.contains_point`` (a maintained,
robust implementation; matplotlib is already a dependency for the figures).
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class FenceCmd(enum.IntEnum):
    RETURN_POINT = 5000
    POLYGON_INCLUSION = 5001
    POLYGON_EXCLUSION = 5002
    CIRCLE_INCLUSION = 5003
    CIRCLE_EXCLUSION = 5004


FENCE_COMMANDS = frozenset(int(c) for c in FenceCmd)


class FenceError(ValueError):
    """A fence that cannot be flown; ``seq`` is the offending item (MISSION_ACK's reason is
    MAV_MISSION_INVALID_PARAM1 for a bad count or radius, MAV_MISSION_UNSUPPORTED otherwise)."""

    def __init__(self, seq: int, why: str, bad_param1: bool = False) -> None:
        super().__init__(f"fence item {seq}: {why}")
        self.seq = seq
        self.bad_param1 = bad_param1


@dataclass(frozen=True)
class Area:
    """One polygon (``vertices_ne_m`` (k, 2)) or circle (``center_ne_m`` (2,), ``radius_m``)."""

    inclusion: bool
    vertices_ne_m: F64 | None = None
    center_ne_m: F64 | None = None
    radius_m: float = 0.0

    @functools.cached_property
    def _polygon(self) -> Any:
        # matplotlib's point-in-polygon, imported only by a fence that has a polygon (0.5 s
        # of every autopilot's start otherwise); built once per area, not once per tick
        from matplotlib.path import Path

        assert self.vertices_ne_m is not None
        return Path(self.vertices_ne_m)

    def contains(self, n_m: float, e_m: float) -> bool:
        if self.vertices_ne_m is not None:
            return bool(self._polygon.contains_point((n_m, e_m)))
        assert self.center_ne_m is not None
        return math.hypot(n_m - self.center_ne_m[0], e_m - self.center_ne_m[1]) <= self.radius_m


@dataclass(frozen=True)
class Geofence:
    areas: tuple[Area, ...] = ()

    @property
    def empty(self) -> bool:
        return not self.areas

    def inside(self, n_m: float, e_m: float) -> bool:
        """True unless (n, e) breaches the fence (module doc)."""
        inclusion = [a for a in self.areas if a.inclusion]
        if inclusion and not any(a.contains(n_m, e_m) for a in inclusion):
            return False
        return not any(a.contains(n_m, e_m) for a in self.areas if not a.inclusion)


@dataclass(frozen=True)
class FenceItem:
    """What the fence needs of a MISSION_ITEM_INT: command, param1, lat/lon degE7."""

    command: int
    param1: float
    lat_e7: int
    lon_e7: int


def fence_from_items(items: Sequence[FenceItem],
                     to_ne: Callable[[float, float], tuple[float, float]]) -> Geofence:
    """The :class:`Geofence` of uploaded items; ``to_ne(lat_deg, lon_deg)`` -> local (n, e) m.
    Raises :class:`FenceError` for an unknown command, a polygon with fewer than 3 vertices or
    whose vertices disagree on the count, or a circle whose radius is not > 0."""
    areas: list[Area] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command not in FENCE_COMMANDS:
            raise FenceError(i, f"command {it.command} is not a fence item")
        if not (-900_000_000 <= it.lat_e7 <= 900_000_000
                and -1_800_000_000 <= it.lon_e7 <= 1_800_000_000):
            raise FenceError(i, "latitude/longitude out of range")
        if it.command == FenceCmd.RETURN_POINT:
            i += 1
            continue
        if it.command in (FenceCmd.CIRCLE_INCLUSION, FenceCmd.CIRCLE_EXCLUSION):
            if not (math.isfinite(it.param1) and it.param1 > 0.0):
                raise FenceError(i, f"circle radius {it.param1!r} must be > 0 m", True)
            n, e = to_ne(it.lat_e7 * 1e-7, it.lon_e7 * 1e-7)
            areas.append(Area(it.command == FenceCmd.CIRCLE_INCLUSION,
                              center_ne_m=np.array([n, e]), radius_m=float(it.param1)))
            i += 1
            continue
        count = int(it.param1) if math.isfinite(it.param1) else 0
        if count < 3 or count != it.param1:
            raise FenceError(i, f"polygon vertex count {it.param1!r} must be an integer >= 3",
                             True)
        if i + count > len(items):
            raise FenceError(i, f"polygon of {count} vertices has only {len(items) - i}")
        vertices = []
        for k in range(i, i + count):
            v = items[k]
            if v.command != it.command or v.param1 != it.param1:
                raise FenceError(k, "polygon vertices must share the command and the count",
                                 True)
            if not (-900_000_000 <= v.lat_e7 <= 900_000_000
                    and -1_800_000_000 <= v.lon_e7 <= 1_800_000_000):
                raise FenceError(k, "latitude/longitude out of range")
            vertices.append(to_ne(v.lat_e7 * 1e-7, v.lon_e7 * 1e-7))
        areas.append(Area(it.command == FenceCmd.POLYGON_INCLUSION,
                          vertices_ne_m=np.array(vertices, dtype=float)))
        i += count
    return Geofence(tuple(areas))
