"""Configuration: typed dataclasses, YAML variants, ``--set key.sub=value`` overrides.

Precedence, highest last: dataclass defaults ← ``--config FILE`` ← ``--set`` (each value
parsed with :func:`load_yaml`, never ``eval``). Unknown keys and wrong types raise
:class:`~clutterkit.errors.UserError` naming the key and the closest valid one.

A config class is a (possibly nested) dataclass whose fields carry defaults; a field's
docstring-like description goes in ``field(metadata={"doc": ...})`` or a comment beside it.
A field states its range in the same metadata, checked by :func:`build` (so by
:func:`load_config`) for every nested dataclass, defaults included:

- ``{"min": a}``, ``{"max": b}``: inclusive bounds of a number; on a list or tuple field,
  of each of its numbers (``size: tuple[int, int] = field(..., metadata={"min": 1})``);
- ``{"above": a}``: an exclusive lower bound, for quantities where ``a`` itself has no
  meaning (a scale factor or a size: ``metadata={"above": 0.0}``), likewise per item;
- ``{"choices": ("a", "b")}``: the allowed values (of each item, for a list or tuple).

Every float, anywhere in an override, must be finite: NaN and ±inf are errors. YAML is read
as :func:`load_yaml` reads it: safe, numbers such as ``1e-4`` or ``1E5`` are floats (YAML 1.1
would read them as strings), and anchors/aliases (``&a``, ``*a``) are refused, so a
"billion laughs" value cannot expand. Error messages are one line of bounded length.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from collections.abc import Collection
from pathlib import Path
from typing import Any, TypeVar

import yaml

from clutterkit.errors import UserError

T = TypeVar("T")


def to_dict(config: Any) -> dict:
    """A plain, YAML-safe dict of a config dataclass (nested dataclasses become dicts)."""
    return _plain(dataclasses.asdict(config))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


MAX_SHOWN = 60
"""Longest quoted value in an error message (characters); longer ones are cut with …."""


def _short(value: Any, limit: int = MAX_SHOWN) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 1] + "…"


class _RefusedAlias(yaml.YAMLError):
    """A YAML anchor or alias in a config value."""


class _ConfigLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that reads ``1e-4`` / ``1E5`` as floats and refuses anchors."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None) is not None:
            mark = event.start_mark
            raise _RefusedAlias(f"YAML anchors and aliases (&name, *name) are not supported "
                                f"(line {mark.line + 1}, column {mark.column + 1}); write the "
                                "value out")
        return super().compose_node(parent, index)


# YAML 1.1 needs a dot and a signed exponent in a float; YAML 1.2 and users do not.
_ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def load_yaml(text: str, where: str) -> Any:
    """Parse YAML ``text`` the config way (see the module doc); a bad text raises
    :class:`UserError` ``"{where}: …"`` in one line."""
    try:
        return yaml.load(text, Loader=_ConfigLoader)  # noqa: S506 - a SafeLoader subclass
    except _RefusedAlias as err:
        raise UserError(f"{where}: {err}") from None
    except yaml.YAMLError as err:
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        mark = getattr(err, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise UserError(f"{where}: not valid YAML ({problem}{at})") from None


def parse_set(assignment: str) -> tuple[list[str], Any]:
    """Split ``"a.b=value"`` into ``(["a", "b"], load_yaml("value"))``."""
    if "=" not in assignment:
        raise UserError(f"--set {_short(assignment)}: expected key=value, e.g. "
                        "--set oos.range=[0.1,0.3]")
    key, raw = assignment.split("=", 1)
    key = key.strip()
    if not key:
        raise UserError(f"--set {_short(assignment)}: empty key")
    value = load_yaml(raw, f"--set {key[:MAX_SHOWN]}") if raw.strip() else None
    return key.split("."), value


def load_config(cls: type[T], config_file: str | Path | None = None,
                sets: list[str] | tuple[str, ...] = ()) -> T:
    """Build a ``cls`` instance from defaults, an optional YAML file and ``--set`` strings.

    The YAML file holds a (partial) mapping of the dataclass's fields; ``sets`` are
    ``"key.sub=value"`` strings applied in order after it. Values are checked by
    :func:`build` (types, ranges, finite floats).
    """
    overrides: dict = {}
    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise UserError(f"--config {path}: no such file")
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as err:
            raise UserError(f"--config {path}: not UTF-8 text (byte at offset {err.start})") from None
        except OSError as err:
            raise UserError(f"--config {path}: cannot read it ({err.strerror or err})") from None
        loaded = load_yaml(text, f"--config {path}") or {}
        if not isinstance(loaded, dict):
            raise UserError(f"--config {path}: expected a mapping of config keys at the top level")
        _deep_update(overrides, loaded)
    for assignment in sets:
        keys, value = parse_set(assignment)
        node = overrides
        for k in keys[:-1]:
            if not isinstance(node.get(k), dict):
                node[k] = {}
            node = node[k]
        node[keys[-1]] = value
    return build(cls, overrides)


def _deep_update(base: dict, new: dict) -> None:
    for k, v in new.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _deep_update(base[k], v)
        else:
            base[k] = v


def build(cls: type[T], overrides: dict, prefix: str = "") -> T:
    """Instantiate dataclass ``cls`` with ``overrides`` (nested dicts) checked field by field.

    Checks types, finiteness and every field's range metadata (``min``, ``above``, ``max``,
    ``choices``; module doc), of nested dataclasses too and of defaults as well as
    overrides; then calls the instance's ``check()`` when it has one.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in overrides.items():
        name = f"{prefix}{key}"
        if key not in fields:
            close = difflib.get_close_matches(str(key), list(fields), n=1, cutoff=0.5)
            hint = f"; did you mean {prefix}{close[0]}?" if close else ""
            names = [prefix + f for f in fields]
            valid = ", ".join(names[:12]) + (f", … ({len(names)} keys)" if len(names) > 12 else "")
            raise UserError(f"unknown config key {_short(name)}{hint} (valid: {valid})")
        _check_finite(value, name)
        kwargs[key] = _coerce(hints[key], value, name)
    instance = cls(**kwargs)
    _check_ranges(instance, prefix, built=set(kwargs))
    check = getattr(instance, "check", None)
    if callable(check):
        check()
    return instance


def _check_finite(value: Any, name: str) -> None:
    """Every float inside ``value`` (lists, tuples, mappings) is finite."""
    if isinstance(value, float) and not math.isfinite(value):
        raise UserError(f"config key {name!r}: {value} is not a finite number")
    if isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            _check_finite(item, f"{name}[{k}]")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_finite(item, f"{name}.{key}")


def _check_ranges(instance: Any, prefix: str, built: Collection[str] = ()) -> None:
    """Range metadata of every field of ``instance``, recursing into nested dataclass values
    (except the fields in ``built``: :func:`build` checked those already)."""
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        _check_range(f, value, f"{prefix}{f.name}")
        if dataclasses.is_dataclass(value) and not isinstance(value, type) and f.name not in built:
            _check_ranges(value, f"{prefix}{f.name}.")


def _check_range(f: dataclasses.Field, value: Any, name: str) -> None:
    """``value`` (or each item of a list/tuple) within ``f``'s ``min``/``above``/``max``/
    ``choices``."""
    low, above, high, choices = (f.metadata.get(k) for k in ("min", "above", "max", "choices"))
    if value is None or (low is None and above is None and high is None and choices is None):
        return
    items = list(enumerate(value)) if isinstance(value, (list, tuple)) else [(None, value)]
    for k, item in items:
        where = name if k is None else f"{name}[{k}]"
        if choices is not None and item not in choices:
            allowed = ", ".join(_short(c, 20) for c in choices)
            raise UserError(f"config key {where!r}: {_short(item)} is not one of {allowed}")
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            continue
        if low is not None and item < low:
            raise UserError(f"config key {where!r}: {item} is below its minimum {low}")
        if above is not None and item <= above:
            raise UserError(f"config key {where!r}: {item} must be above {above}")
        if high is not None and item > high:
            raise UserError(f"config key {where!r}: {item} is above its maximum {high}")


def _coerce(hint: Any, value: Any, name: str) -> Any:
    """Check ``value`` against type ``hint``; convert ints to floats and lists to tuples."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise UserError(f"config key {name!r}: expected a mapping, got {_short(value)}")
        return build(hint, value, prefix=f"{name}.")
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in args:
            if option is type(None):
                continue
            try:
                return _coerce(option, value, name)
            except UserError as err:
                errors.append(str(err))
        raise UserError(errors[0] if errors else f"config key {name!r}: bad value {_short(value)}")
    if origin is typing.Literal:
        if value not in args:
            choices = ", ".join(repr(a) for a in args)
            raise UserError(f"config key {name!r}: {_short(value)} is not one of {choices}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise UserError(f"config key {name!r}: expected a list, got {_short(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise UserError(f"config key {name!r}: expected {len(args)} values, got {_short(value)}")
            return tuple(_coerce(a, v, f"{name}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True)))
        item = args[0] if args else Any
        items = [_coerce(item, v, f"{name}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, dict):
            raise UserError(f"config key {name!r}: expected a mapping, got {_short(value)}")
        return dict(value)
    if hint is Any:
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"config key {name!r}: expected a number, got {_short(value)}")
        if not math.isfinite(value):
            raise UserError(f"config key {name!r}: {value} is not a finite number")
        return float(value)
    if hint is int:
        if isinstance(value, float) and value.is_integer():
            return int(value)  # 1e5 written for 100000
        if isinstance(value, bool) or not isinstance(value, int):
            raise UserError(f"config key {name!r}: expected an integer, got {_short(value)}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise UserError(f"config key {name!r}: expected true or false, got {_short(value)}")
        return value
    if hint is str:
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            raise UserError(f"config key {name!r}: expected a string, got {_short(value)}")
        return str(value)
    if isinstance(hint, type) and not isinstance(value, hint):
        raise UserError(f"config key {name!r}: expected {hint.__name__}, got {_short(value)}")
    return value
