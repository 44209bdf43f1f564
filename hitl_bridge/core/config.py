"""One loader for every configuration file: YAML into frozen dataclasses.

Every file under ``configs/`` starts with ``kind: NAME``; the kind selects the dataclass
(registered with :func:`register_kind`).  The loader checks, recursively:

* unknown keys and missing keys (a field without a default is required);
* types: ``float`` accepts ints, ``int`` and ``float`` never accept booleans, ``tuple[float, ...]``
  and fixed-length tuples, nested dataclasses, ``Enum`` (by value), ``Literal``, ``X | None``;
* non-finite numbers (NaN, inf) anywhere;
* ranges declared on a field with :func:`num` (``gt``, ``ge``, ``lt``, ``le``);
* cross-field rules in a dataclass's ``validate()`` method, which raises :class:`Invalid`;
* with :func:`check_references`, the files a dataclass names in its ``config_references()``
  (a scenario's vehicle, sim, autopilot and controller; an autopilot's output map), each error
  naming the bad file and key and the chain of files that referenced it.

Any violation raises :class:`ConfigError` whose message is one line naming the file, the key
path and what was expected.  Nothing is half-built: the object exists only if all of it is valid.

Hostile or broken files are refused before they cost anything (:data:`MAX_FILE_BYTES`,
:data:`MAX_VALUES`, :data:`MAX_DEPTH`, :data:`MAX_SCALAR_CHARS`): a YAML alias names a value
already parsed, so nine aliases of nine aliases of ... make a 400-byte file that expands to
millions of values; the loader counts each value as often as aliases repeat it *while
composing* and stops at the limit, before anything is constructed, walked or printed. Error
messages quote values with :func:`short` (reprlib limits), never the whole value.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
import reprlib
import types
import typing
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

# The shipped configs are at most 7.3 kB, 238 values and 5 levels deep (vehicle.yaml); the
# limits are far above what a hand-written file needs and far below what costs time or memory.
#: Bytes read from a config file; a longer file is refused unread.
MAX_FILE_BYTES = 1 << 20
#: Values (scalars, lists, mappings) in a file, each counted as often as aliases repeat it.
MAX_VALUES = 100_000
#: Nesting levels of lists and mappings (the composer recurses once per level).
MAX_DEPTH = 32
#: Characters in one scalar (below Python's 4300-digit limit on int(), so a long number is
#: refused with its key instead of a ValueError from the YAML constructor).
MAX_SCALAR_CHARS = 4096
#: Characters of a key path in an error message.
_MAX_KEY_CHARS = 120

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxset = 5
_REPR.maxdict = 4
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlong = 40


def short(value: object, limit: int = 80) -> str:
    """``repr(value)`` within ``limit`` characters, at a cost bounded whatever the value's
    size (reprlib: a few items per level, three levels): for error messages."""
    try:
        text = _REPR.repr(value)
    except Exception:  # noqa: BLE001 (a repr that fails must not hide the error it describes)
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _short_key(key: str) -> str:
    return key if len(key) <= _MAX_KEY_CHARS else key[: _MAX_KEY_CHARS - 3] + "..."


class ConfigError(ValueError):
    """A configuration file is wrong. ``str(err)`` is one line for the user."""

    def __init__(self, file: str, key: str, expected: str, got: object = dataclasses.MISSING,
                 *, via: tuple[str, ...] = ()):
        self.file = file
        self.key = key
        self.expected = expected
        self.got = got
        #: ``"file: key"`` of the files that referenced this one, outermost first
        self.via = via
        where = f"{file}: {_short_key(key)}" if key else file
        msg = f"{where}: expected {expected}"
        if got is not dataclasses.MISSING:
            msg += f", got {short(got)}"
        if via:
            msg += f" (referenced by {' -> '.join(via)})"
        super().__init__(msg)

    def referenced_by(self, file: str, key: str) -> ConfigError:
        """This error as seen from ``file``, whose ``key`` names the file it is about."""
        return ConfigError(self.file, self.key, self.expected, self.got,
                           via=(f"{file}: {key}", *self.via))


class Invalid(ValueError):
    """Raised by a dataclass's ``validate()``: ``key`` is relative to that dataclass."""

    def __init__(self, key: str, expected: str, got: object = dataclasses.MISSING):
        super().__init__(f"{key}: expected {expected}")
        self.key = key
        self.expected = expected
        self.got = got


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
    # The schemas live next to their consumers; importing them registers their kinds. Which
    # modules those are is declared in pyproject.toml (entry points of the group below), so
    # that this bottom layer names no module above it; a plug-in package adds its own kinds
    # the same way.
    import importlib
    from importlib.metadata import entry_points

    for ep in entry_points(group=SCHEMA_ENTRY_POINTS):
        importlib.import_module(ep.value)


#: The entry-point group that lists the modules registering config kinds.
SCHEMA_ENTRY_POINTS = "hitl_bridge.config_kinds"


class _TooBig(Exception):
    """Raised by :class:`_Loader` while composing; ``read_yaml`` makes it a ConfigError."""

    def __init__(self, key: str, expected: str):
        super().__init__(key)
        self.key = key
        self.expected = expected


class _Loader(yaml.SafeLoader):
    """SafeLoader that refuses, while composing, what would be too big to construct
    (:data:`MAX_VALUES` counted through aliases, :data:`MAX_DEPTH`, :data:`MAX_SCALAR_CHARS`,
    recursive aliases) with the key path where it happened; and reads ``1e6`` and ``1.0e6`` as
    numbers (YAML 1.2 does; PyYAML's YAML 1.1 resolver wants ``1.0e+6`` and would hand the
    user a string)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._path: list[str | int | None] = []
        #: id(node) -> its number of values with aliases expanded; a node is in here once
        #: composed, so an alias to a node not in here is an alias inside its own anchor
        self._expanded: dict[int, int] = {}

    def _key(self) -> str:
        key = ""
        for label in self._path:
            if label is not None:
                key = _join(key, label)
        return key or "(top level)"

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node:
        if isinstance(index, yaml.ScalarNode):  # the value of a mapping key
            label: str | int | None = str(index.value)
        elif isinstance(index, int):  # an item of a sequence
            label = index
        else:  # the root, or a mapping key itself
            label = None if parent is None else "(a key)"
        self._path.append(label)
        if len(self._path) > MAX_DEPTH:
            raise _TooBig(self._key(), f"at most {MAX_DEPTH} levels of nested lists and "
                          "mappings")
        alias = self.check_event(yaml.AliasEvent)
        node = super().compose_node(parent, index)
        assert node is not None  # the stubs say Optional; PyYAML always returns a node here
        if alias:
            size = self._expanded.get(id(node))
            if size is None:
                raise _TooBig(self._key(), "no alias inside the value it names (a recursive "
                              "alias)")
        else:
            if isinstance(node, yaml.ScalarNode):
                if len(node.value) > MAX_SCALAR_CHARS:
                    raise _TooBig(self._key(), f"a value of at most {MAX_SCALAR_CHARS} "
                                  f"characters (this one has {len(node.value)})")
                size = 1
            elif isinstance(node, yaml.SequenceNode):
                size = 1 + sum(self._expanded[id(c)] for c in node.value)
            else:
                size = 1 + sum(self._expanded[id(k)] + self._expanded[id(v)]
                               for k, v in node.value)
            self._expanded[id(node)] = size
        if size > MAX_VALUES:
            raise _TooBig(self._key(), f"at most {MAX_VALUES} values in the file with its "
                          f"aliases expanded (this one expands to {size})")
        self._path.pop()
        return node


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def _read_text(path: str | Path, file: str) -> str:
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(file, "", "an existing file") from None
    except OSError as exc:
        raise ConfigError(file, "", f"a readable file ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise ConfigError(file, "", f"a config file of at most {MAX_FILE_BYTES} bytes (the "
                          f"shipped ones are below 8 kB)", "a longer file")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        where = _undecodable_key(raw)
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ConfigError(file, where, f"UTF-8 text (byte 0x{raw[exc.start]:02x} at line "
                          f"{line}, column {col} is not)") from None


def _undecodable_key(raw: bytes) -> str:
    """The key path of the first value holding a byte that is not UTF-8, "" if not found (in
    a comment or a key, or the file does not parse)."""
    try:
        data = yaml.load(raw.decode("utf-8", errors="replace"), Loader=_Loader)  # noqa: S506
    except (yaml.YAMLError, _TooBig, ValueError):
        return ""
    stack: list[tuple[str, Any]] = [("", data)]
    while stack:  # bounded: the loader refused more than MAX_VALUES values
        key, value = stack.pop()
        if isinstance(value, str) and "\ufffd" in value:
            return key
        if isinstance(value, Mapping):
            stack.extend((_join(key, str(k)), v) for k, v in reversed(list(value.items())))
        elif isinstance(value, list):
            stack.extend((_join(key, i), v) for i, v in reversed(list(enumerate(value))))
    return ""


#: parsed files by (path, mtime_ns, size), when :func:`cache_parsed_files` turned it on
_PARSED: dict[tuple[str, int, int], Mapping[str, Any]] | None = None


def cache_parsed_files() -> None:
    """Parse each config file once in this process (a campaign worker flies hundreds of runs
    from the same files: parsing them was 40 % of a 10-s run's CPU). A file that changes
    (mtime or size) is parsed again; the dataclasses are still built, and checked, anew."""
    global _PARSED
    if _PARSED is None:
        _PARSED = {}


def read_yaml(path: str | Path) -> tuple[str, Mapping[str, Any]]:
    """Read a YAML mapping; errors become :class:`ConfigError`."""
    file = str(path)
    if _PARSED is not None:
        try:
            st = Path(path).stat()
        except OSError:
            pass  # _read_text says what is wrong
        else:
            ck = (str(Path(path).resolve()), st.st_mtime_ns, st.st_size)
            if ck not in _PARSED:
                _PARSED[ck] = _parse_yaml(path, file)
            return file, _PARSED[ck]
    return file, _parse_yaml(path, file)


def _parse_yaml(path: str | Path, file: str) -> Mapping[str, Any]:
    text = _read_text(path, file)
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 (a SafeLoader subclass)
    except _TooBig as exc:
        raise ConfigError(file, exc.key, exc.expected) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None)
        detail = [f"line {mark.line + 1}"] if mark is not None else []
        if problem:
            detail.append(short(str(problem), 60).strip("'\""))
        raise ConfigError(file, "", "valid YAML" + (f" ({': '.join(detail)})" if detail
                                                    else "")) from None
    if not isinstance(data, Mapping):
        raise ConfigError(file, "", "a mapping of keys to values", data)
    return data


def load(path: str | Path, cls: type[T] | None = None) -> T:
    """Load a config file. With ``cls`` the file's ``kind`` must match that class."""
    file, data = read_yaml(path)
    kinds = known_kinds()
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in kinds:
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
        if not -(2**63) <= value < 2**63:  # every int here ends in numpy or numba
            raise ConfigError(file, key, "an integer of 64 bits (|n| < 2**63)", value)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(file, key, "a number", value)
        try:
            as_float = float(value)
        except OverflowError:  # an int beyond 1.8e308
            raise ConfigError(file, key, "a finite number", value) from None
        if not math.isfinite(as_float):
            raise ConfigError(file, key, "a finite number", value)
        return as_float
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


def check_value(cls: type[Any], name: str, value: Any, file: str, key: str) -> Any:
    """``value`` for field ``name`` of dataclass ``cls``, checked by the rules a file's value
    gets (type, finiteness, range), errors naming ``key`` (e.g. the flag that gave it)."""
    f = {f.name: f for f in dataclasses.fields(cls)}[name]
    built = _build(typing.get_type_hints(cls)[name], value, file, key)
    _check_range(built, f.metadata, file, key)
    return built


@dataclasses.dataclass(frozen=True, slots=True)
class Reference:
    """A config file that a config names (returned by a dataclass's ``config_references()``).

    ``key``: where the name is in the referencing file; ``path``: the file, resolved; ``cls``:
    the dataclass it must load into; ``missing``: what to expect when the file does not exist;
    ``given``: the value as written, if not the path (a controller's short name).
    """

    key: str
    path: Path
    cls: type[Any]
    missing: str = "the path of an existing config file"
    given: str | None = None


def check_references(obj: object, file: str, *, _seen: frozenset[Path] = frozenset()
                     ) -> list[ConfigError]:
    """Load every file ``obj`` references (its ``config_references()``), and theirs; one
    :class:`ConfigError` per bad file, naming the referencing chain. Empty if all is well."""
    refs: list[Reference] = getattr(obj, "config_references", list)()
    errors: list[ConfigError] = []
    for ref in refs:
        if not ref.path.is_file():
            errors.append(ConfigError(file, ref.key, ref.missing,
                                      ref.given if ref.given is not None else str(ref.path)))
            continue
        where = ref.path.resolve()
        if where in _seen:  # a file referencing itself, directly or not
            errors.append(ConfigError(file, ref.key, "a file that does not reference itself",
                                      str(ref.path)))
            continue
        try:
            child = load(ref.path, ref.cls)
        except ConfigError as exc:
            errors.append(exc.referenced_by(file, ref.key))
            continue
        errors.extend(e.referenced_by(file, ref.key)
                      for e in check_references(child, str(ref.path), _seen=_seen | {where}))
    return errors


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
