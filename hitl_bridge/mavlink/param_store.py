"""Named, typed, bounded parameters that the MAVLink PARAM protocol exposes.

The autopilot registers what a user may tune in flight (controller gains, observer gains,
allocator weights, mission settings) with a getter and a setter; :mod:`hitl_bridge.standin.gcs`
serves them. Names follow MAVLink's limit (at most 16 ASCII characters, PX4's upper-case
style). Values are float64 inside; the wire carries float32 (REAL32) or int32 (INT32, encoded
bytewise like PX4 does: the int's four bytes in the float field).

Refusals (``set`` returns ``(False, reason)`` and calls no setter): unknown name, read-only,
non-finite value, non-integral value for an INT32, out of bounds, or a setter that raises
``ValueError``.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

#: MAVLink's param_id is char[16], NUL-terminated only when shorter.
MAX_NAME_LEN = 16


class ParamType(enum.IntEnum):
    """MAV_PARAM_TYPE values PX4 and the store use (PX4 params are int32 or float32, nothing
    else)."""

    INT32 = mavlink2.MAV_PARAM_TYPE_INT32  # 6
    REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32  # 9


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter: bounds are inclusive unless the ``*_exclusive`` flag says otherwise."""

    name: str
    ptype: ParamType
    getter: Callable[[], float]
    setter: Callable[[float], None] | None
    min_value: float = -math.inf
    max_value: float = math.inf
    min_exclusive: bool = False
    max_exclusive: bool = False
    description: str = ""

    def check(self, value: float) -> str | None:
        """Why ``value`` cannot be set (a short text), None if it can."""
        if self.setter is None:
            return f"{self.name} is read-only"
        if not math.isfinite(value):
            return f"{self.name}: value must be finite"
        if self.ptype == ParamType.INT32:
            if value != int(value) or not -(2**31) <= value < 2**31:
                return f"{self.name}: value must be an int32"
        lo, hi = self.min_value, self.max_value
        if value < lo or (self.min_exclusive and value == lo):
            return f"{self.name}: {value:g} below {'>' if self.min_exclusive else '>='}{lo:g}"
        if value > hi or (self.max_exclusive and value == hi):
            return f"{self.name}: {value:g} above {'<' if self.max_exclusive else '<='}{hi:g}"
        return None


class ParamStore:
    """An ordered set of :class:`Param` (the order is the PARAM protocol's index)."""

    def __init__(self) -> None:
        self._params: list[Param] = []
        self._index: dict[str, int] = {}

    def __len__(self) -> int:
        return len(self._params)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def names(self) -> list[str]:
        return [p.name for p in self._params]

    def add(self, name: str, getter: Callable[[], float],
            setter: Callable[[float], None] | None = None, *,
            ptype: ParamType = ParamType.REAL32, min_value: float = -math.inf,
            max_value: float = math.inf, min_exclusive: bool = False,
            max_exclusive: bool = False, description: str = "") -> Param:
        """Register a parameter. Raises ValueError for a bad or duplicate name."""
        if not name or len(name) > MAX_NAME_LEN or not name.isascii() or "\0" in name:
            raise ValueError(f"parameter name {name!r}: 1-{MAX_NAME_LEN} ASCII characters")
        if name in self._index:
            raise ValueError(f"parameter {name!r} registered twice")
        param = Param(name, ptype, getter, setter, min_value, max_value, min_exclusive,
                      max_exclusive, description)
        self._index[name] = len(self._params)
        self._params.append(param)
        return param

    def add_field(self, name: str, holder: object, attr: str, field: str, *,
                  description: str = "", **bounds: float) -> Param:
        """Expose field ``field`` of the frozen dataclass at ``holder.<attr>``; a set replaces
        that dataclass (``dataclasses.replace``), so the holder sees the new value on its next
        use. Bounds default to the field's :func:`hitl_bridge.core.config.num` range; ``bounds``
        (``min_value``/``max_value``) override them. ``int`` fields become INT32."""
        obj = getattr(holder, attr)
        fields = {f.name: f for f in dataclasses.fields(obj)}
        if field not in fields:
            raise ValueError(f"{type(obj).__name__} has no field {field!r}")
        meta = fields[field].metadata
        kw: dict[str, Any] = {}
        for key, is_min, excl in (("gt", True, True), ("ge", True, False),
                                  ("lt", False, True), ("le", False, False)):
            if meta.get(key) is not None:
                kw["min_value" if is_min else "max_value"] = float(meta[key])
                kw["min_exclusive" if is_min else "max_exclusive"] = excl
        kw.update(bounds)
        is_int = isinstance(getattr(obj, field), int) and not isinstance(getattr(obj, field),
                                                                         bool)

        def get() -> float:
            return float(getattr(getattr(holder, attr), field))

        def put(value: float) -> None:
            cur = getattr(holder, attr)
            new = dataclasses.replace(cur, **{field: int(value) if is_int else float(value)})
            check = getattr(new, "validate", None)
            if callable(check):
                check()  # a cross-field rule (hitl_bridge.core.config.Invalid, a ValueError)
            setattr(holder, attr, new)

        return self.add(name, get, put, ptype=ParamType.INT32 if is_int else ParamType.REAL32,
                        description=description, **kw)

    def param(self, index: int) -> Param:
        return self._params[index]

    def index_of(self, name: str) -> int:
        """Index of ``name``; raises KeyError if unknown."""
        return self._index[name]

    def get(self, name: str) -> float:
        return float(self._params[self._index[name]].getter())

    def set(self, name: str, value: float) -> tuple[bool, str]:
        """Set ``name`` to ``value`` after the checks in the module doc: (ok, reason)."""
        i = self._index.get(name)
        if i is None:
            return False, f"unknown parameter {name}"
        param = self._params[i]
        why = param.check(float(value))
        if why is not None:
            return False, why
        assert param.setter is not None
        try:
            param.setter(float(value))
        except ValueError as exc:
            return False, f"{name}: {exc}"
        return True, ""
