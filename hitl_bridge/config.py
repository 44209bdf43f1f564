"""One loader for every configuration file: YAML into frozen dataclasses.

Every file under ``configs/`` starts with ``kind: NAME``; the kind selects the dataclass
(registered with :func:`register_kind`).  The loader checks, recursively:

* unknown keys and missing keys (a field without a default is required);
* types: ``float`` accepts ints, ``int`` and ``float`` never accept booleans, ``tuple[float, ...]``
  and fixed-length tuples, nested dataclasses, ``Enum`` (by value), ``Literal``, ``X | None``;
* non-finite numbers (NaN, inf) anywhere;
* ranges declared on a field with :func:`num` (``gt``, ``ge``, ``lt``, ``le``);
* cross-field rules in a dataclass's ``validate()`` method, which raises :class:`Invalid`.

Any violation raises :class:`ConfigError` whose message is one line naming the file, the key
path and what was expected.  Nothing is half-built: the object exists only if all of it is valid.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration file is wrong. ``str(err)`` is one line for the user."""

    def __init__(self, file: str, key: str, expected: str, got: object = dataclasses.MISSING):
        self.file = file
        self.key = key
        self.expected = expected
        self.got = got
        where = f"{file}: {key}" if key else file
        msg = f"{where}: expected {expected}"
        if got is not dataclasses.MISSING:
            msg += f", got {_short(got)}"
        super().__init__(msg)


class Invalid(ValueError):
    """Raised by a dataclass's ``validate()``: ``key`` is relative to that dataclass."""

    def __init__(self, key: str, expected: str, got: object = dataclasses.MISSING):
        super().__init__(f"{key}: expected {expected}")
        self.key = key
        self.expected = expected
        self.got = got


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def num(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
) -> Any:
    """A numeric dataclass field with a range the loader checks."""
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


_KINDS: dict[str, type[Any]] = {}


def register_kind(name: str) -> Callable[[type[T]], type[T]]:
    """Class decorator: files with ``kind: name`` load into this dataclass."""

    def deco(cls: type[T]) -> type[T]:
        _KINDS[name] = cls
        return cls

    return deco


def known_kinds() -> dict[str, type[Any]]:
    _import_schemas()
    return dict(_KINDS)


def _import_schemas() -> None:
    # The schemas live next to their consumers; importing them registers their kinds.
    import importlib

    for mod in _SCHEMA_MODULES:
        importlib.import_module(mod)


#: Modules that register config kinds. Add yours here.
_SCHEMA_MODULES: list[str] = ["hitl_bridge.sim.params", "hitl_bridge.link.outputs",
                               "hitl_bridge.control.attitude", "hitl_bridge.control.autopilot",
                               "hitl_bridge.experiments.scenario", "hitl_bridge.link.link_faults"]


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``1e6`` and ``1.0e6`` as numbers (YAML 1.2 does; PyYAML's
    YAML 1.1 resolver wants ``1.0e+6`` and would hand the user a string)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def read_yaml(path: str | Path) -> tuple[str, Mapping[str, Any]]:
    """Read a YAML mapping; errors become :class:`ConfigError`."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(file, "", "an existing file") from None
    except OSError as exc:
        raise ConfigError(file, "", f"a readable file ({exc.strerror})") from None
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(file, "", f"valid YAML{line}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(file, "", "a mapping of keys to values", data)
    return file, data


def load(path: str | Path, cls: type[T] | None = None) -> T:
    """Load a config file. With ``cls`` the file's ``kind`` must match that class."""
    file, data = read_yaml(path)
    kinds = known_kinds()
    kind = data.get("kind")
    if kind not in kinds:
        raise ConfigError(file, "kind", f"one of {sorted(kinds)}", kind)
    target = kinds[kind]
    if cls is not None and target is not cls:
        wanted = [k for k, v in kinds.items() if v is cls]
        raise ConfigError(file, "kind", f"{wanted[0] if wanted else cls.__name__!r}", kind)
    body = {k: v for k, v in data.items() if k != "kind"}
    return typing.cast(T, from_dict(target, body, file))


def from_dict(cls: type[T], data: Any, file: str = "<dict>", key: str = "") -> T:
    """Build dataclass ``cls`` from plain data, checking everything (see module doc)."""
    return typing.cast(T, _build(cls, data, file, key))


def _join(key: str, sub: str | int) -> str:
    if isinstance(sub, int):
        return f"{key}[{sub}]"
    return f"{key}.{sub}" if key else sub


def _build(tp: Any, value: Any, file: str, key: str) -> Any:
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _build_dataclass(tp, value, file, key)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return _build(non_none[0], value, file, key)
        raise TypeError(f"unsupported union {tp}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(file, key, "one of " + ", ".join(repr(a) for a in args), value)
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(file, key, "a list", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_build(args[0], v, file, _join(key, i)) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(file, key, f"a list of {len(args)} items", value)
        return tuple(_build(a, v, file, _join(key, i))
                     for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(file, key, "a mapping", value)
        kt, vt = args
        return {_build(kt, k, file, key): _build(vt, v, file, _join(key, str(k)))
                for k, v in value.items()}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        allowed = [m.value for m in tp]
        if value not in allowed:
            raise ConfigError(file, key, "one of " + ", ".join(repr(a) for a in allowed), value)
        return tp(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(file, key, "true or false", value)
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(file, key, "an integer", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(file, key, "a number", value)
        if not math.isfinite(value):
            raise ConfigError(file, key, "a finite number", value)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(file, key, "a string", value)
        return value
    if tp is Any:
        return value
    raise TypeError(f"config loader does not support type {tp!r} at {key}")


def _range_text(meta: Mapping[str, Any]) -> str:
    parts = []
    for name, sym in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(name) is not None:
            parts.append(f"{sym} {meta[name]:g}")
    return "a number " + " and ".join(parts)


def _check_range(value: Any, meta: Mapping[str, Any], file: str, key: str) -> None:
    if not any(meta.get(n) is not None for n in ("gt", "ge", "lt", "le")):
        return
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if not isinstance(v, int | float):
            continue
        ok = (
            (meta.get("gt") is None or v > meta["gt"])
            and (meta.get("ge") is None or v >= meta["ge"])
            and (meta.get("lt") is None or v < meta["lt"])
            and (meta.get("le") is None or v <= meta["le"])
        )
        if not ok:
            raise ConfigError(file, key, _range_text(meta), v)


def _build_dataclass(cls: type[Any], value: Any, file: str, key: str) -> Any:
    if not isinstance(value, Mapping):
        raise ConfigError(file, key or "(top level)", f"a mapping for {cls.__name__}", value)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = [k for k in value if k not in fields]
    if unknown:
        raise ConfigError(
            file, _join(key, str(unknown[0])), "one of the keys " + ", ".join(fields),
            "an unknown key",
        )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        sub = _join(key, name)
        if name not in value:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(file, sub, "this key (it is required)")
            continue
        built = _build(hints[name], value[name], file, sub)
        _check_range(built, f.metadata, file, sub)
        kwargs[name] = built
    try:
        obj = cls(**kwargs)
        validate = getattr(obj, "validate", None)
        if validate is not None:
            validate()
    except Invalid as exc:
        raise ConfigError(file, _join(key, exc.key), exc.expected, exc.got) from None
    return obj


def replace_path(obj: T, dotted: str, value: Any) -> T:
    """Return a copy of frozen dataclass ``obj`` with ``a.b.c`` set to ``value`` (validated)."""
    head, _, rest = dotted.partition(".")
    if not dataclasses.is_dataclass(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        raise KeyError(dotted)
    if rest:
        value = replace_path(getattr(obj, head), rest, value)
    new: Any = dataclasses.replace(obj, **{head: value})  # type: ignore[type-var]
    validate = getattr(new, "validate", None)
    if validate is not None:
        validate()
    return typing.cast(T, new)
