"""Packed-array layouts: one declaration of a flat float64 array's fields by name and size.

The numba kernels take flat arrays (a state, a parameter vector, a work buffer) and index them
with module-level integers, which numba compiles in as constants. :class:`PackedLayout` is the
one way those integers are made: fields are declared in order with their size and meaning,
the offsets follow, and :meth:`PackedLayout.table` renders the declaration as the
reStructuredText table the module's docstring shows::

    STATE = PackedLayout("wind state", [
        ("u", 1, "Dryden u filter state, m/s"),
        ("v", 2, "Dryden v filter states"),
    ])
    S_U: Final = STATE.offset("u")      # 0
    S_V: Final = STATE.offset("v")      # 1
    N_STATE: Final = STATE.size         # 3

A layout can continue another (``start=``) or leave a field's size to a later count
(:meth:`offset` of the name after it is then the first free index).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = ["Field", "PackedLayout"]


@dataclass(frozen=True, slots=True)
class Field:
    """One field: ``name``, first index ``offset``, ``size`` entries, ``doc`` (unit, frame)."""

    name: str
    offset: int
    size: int
    doc: str


class PackedLayout:
    """Fields of a flat array in declaration order; offsets are running sums of the sizes."""

    def __init__(self, title: str, fields: Iterable[tuple[str, int, str]], *,
                 start: int = 0) -> None:
        self.title = title
        self.start = start
        self._fields: dict[str, Field] = {}
        i = start
        for name, size, doc in fields:
            if name in self._fields:
                raise ValueError(f"{title}: field {name!r} declared twice")
            if size < 0:
                raise ValueError(f"{title}: field {name!r} has size {size}")
            self._fields[name] = Field(name, i, size, doc)
            i += size
        #: one past the last index: the array's length when ``start`` is 0
        self.end = i

    @property
    def size(self) -> int:
        """Entries declared (``end - start``)."""
        return self.end - self.start

    @property
    def fields(self) -> Sequence[Field]:
        return tuple(self._fields.values())

    def offset(self, name: str) -> int:
        """First index of field ``name``."""
        return self._fields[name].offset

    def size_of(self, name: str) -> int:
        """Entries of field ``name``."""
        return self._fields[name].size

    def slice(self, name: str) -> slice:
        """The index range of field ``name``."""
        f = self._fields[name]
        return slice(f.offset, f.offset + f.size)

    def table(self) -> str:
        """The declaration as a reStructuredText table (slice, name, meaning)."""
        rows = [(f"{f.offset}" if f.size == 1 else f"{f.offset}:{f.offset + f.size}", f.name,
                 f.doc) for f in self._fields.values()]
        w = [max(len(h), *(len(r[k]) for r in rows)) for k, h in
             enumerate(("index", "field", "meaning"))]
        rule = "  ".join("=" * n for n in w)
        head = "  ".join(h.ljust(n) for h, n in zip(("index", "field", "meaning"), w,
                                                      strict=True)).rstrip()
        body = ["  ".join(c.ljust(n) for c, n in zip(r, w, strict=True)).rstrip() for r in rows]
        return "\n".join([f"{self.title} ({self.size} entries):", "", rule, head, rule, *body,
                          rule])
