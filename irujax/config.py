"""Typed configuration: frozen dataclasses, dotted overrides, JSON round trips.

Each stage owns a frozen parameter dataclass in its own module (``GroundParams`` in
``irujax.stages.ground``, ...); ``irujax.pipeline.PipelineConfig`` composes them. This module holds
the generic machinery every config uses:

- ``apply_overrides(cfg, ["ground.distance_threshold=0.08", "frames=50"])``: dotted
  assignments, values parsed with ``ast.literal_eval`` (bare words are taken as strings),
  applied with ``dataclasses.replace`` so that ``__post_init__`` validation runs again.
- ``to_dict`` / ``from_dict``: the resolved config as plain JSON-able data, written next to
  every result, and read back.
"""

import ast
import dataclasses
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

from irujax.errors import ConfigError

C = TypeVar("C")


def _parse_value(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _coerce(value: Any, annotation: Any, where: str) -> Any:
    """Light coercion of a parsed override to the field's annotated type."""
    origin = typing.get_origin(annotation)
    if annotation is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if annotation is bool and isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    if annotation is bool and not isinstance(value, bool):
        raise ConfigError(f"expected true/false (True/False), got {value!r}", field=where)
    if annotation in (int, float, str) and not isinstance(value, annotation):
        raise ConfigError(f"expected {annotation.__name__}, got {value!r}", field=where)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if value is None:
            return None
        if len(args) == 1:
            return _coerce(value, args[0], where)
    return value


def replace_path(cfg: C, dotted: str, value: Any, *, _full: str | None = None) -> C:
    """``cfg`` with the field at ``dotted`` (``"outliers.std_ratio"``) set to ``value``."""
    full = _full or dotted
    head, _, rest = dotted.partition(".")
    if not dataclasses.is_dataclass(cfg):
        raise ConfigError(f"cannot set {head!r} on a {type(cfg).__name__}", field=full)
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    if head not in fields:
        raise ConfigError(
            f"unknown config field {head!r}; known: {', '.join(sorted(fields))}", field=full
        )
    if rest:
        new = replace_path(getattr(cfg, head), rest, value, _full=full)
    else:
        hints = typing.get_type_hints(type(cfg))
        new = _coerce(value, hints.get(head, Any), full)
    try:
        return dataclasses.replace(cfg, **{head: new})
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e), field=full) from None


def apply_overrides(cfg: C, overrides: Iterable[str]) -> C:
    """Applies ``key.sub=value`` strings in order (the CLI's repeated ``--set``).

    >>> import dataclasses
    >>> @dataclasses.dataclass(frozen=True)
    ... class P:
    ...     eps: float = 0.5
    ...     name: str = "a"
    >>> apply_overrides(P(), ["eps=1", "name=b"])
    P(eps=1.0, name='b')
    """
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"expected KEY=VALUE, got {item!r}", field="--set")
        cfg = replace_path(cfg, key.strip(), _parse_value(text.strip()))
    return cfg


def to_dict(cfg: Any) -> Any:
    """A JSON-able view of a (nested) config dataclass; tuples become lists."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, (tuple, list)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, Mapping):
        return {str(k): to_dict(v) for k, v in cfg.items()}
    return cfg


def from_dict(cls: type[C], data: Mapping[str, Any], *, where: str = "") -> C:
    """Rebuilds a config dataclass of type ``cls`` from ``to_dict`` output (unknown keys fail)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - fields
    if unknown:
        raise ConfigError(f"unknown config field(s) {sorted(unknown)}", field=where or cls.__name__)
    kwargs = {}
    for name, value in data.items():
        ann = hints.get(name, Any)
        sub = f"{where}.{name}" if where else name
        if isinstance(ann, type) and dataclasses.is_dataclass(ann) and isinstance(value, Mapping):
            kwargs[name] = from_dict(ann, value, where=sub)
        else:
            kwargs[name] = _coerce(value, ann, sub)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        raise ConfigError(str(e), field=where or cls.__name__) from None
