"""Dataclass configs as typed options: command-line flags, `KEY=VALUE` overrides and JSON.

The one way from a config's fields to what a user types. A field is declared with `option`:
its type comes from its annotation; its help text, group, choices and minimum from its
metadata, and `check_fields` applies the choices and minimums. Used by `TrainConfig` (`daor
train`, a flag per field; `daor reproduce` and `daor demo`, ``--set KEY=VALUE``; JSON lists
back to tuples), `PlanConfig` (`daor plan`) and the ROS nodes' options (`daor ros node`,
`daor ros sim`).
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Iterable
from typing import Any

from daor.common.checks import check_count, check_number
from daor.common.errors import InputError

_TRUE, _FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def option(default: Any, group: str | None, help_text: str,
           choices: tuple[str, ...] | None = None, minimum: float | None = None) -> Any:
    """A config field with its CLI help, its help group (or None) and the checks
    `check_fields` applies to it."""
    meta: dict[str, Any] = {"help": help_text}
    if group is not None:
        meta["group"] = group
    if choices is not None:
        meta["choices"] = choices
    if minimum is not None:
        meta["minimum"] = minimum
    return dataclasses.field(default=default, metadata=meta)


def check_fields(config: Any) -> None:
    """InputError for the first field of `config` outside its choices, or, where it has a
    minimum, not a whole number (an int field) or a finite number (a float field) at least
    that minimum (`daor.common.checks`)."""
    types = field_types(type(config))
    for f in dataclasses.fields(config):
        value, meta = getattr(config, f.name), f.metadata
        if "choices" in meta and value not in meta["choices"]:
            raise InputError(f"unknown `{f.name}` {value!r} ({'|'.join(meta['choices'])})")
        if "minimum" in meta:
            check = check_count if types[f.name] is int else check_number
            check(value, f.name, meta["minimum"])


def field_types(cls: type) -> dict[str, Any]:
    """Field name → its annotated type (with postponed annotations evaluated)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _element(kind: Any) -> Any | None:
    """The element type of a `tuple[X, ...]` annotation, else None."""
    if typing.get_origin(kind) is tuple:
        return typing.get_args(kind)[0]
    return None


def _is(value: Any, kind: Any) -> bool:
    """Whether a JSON value is of scalar type `kind` (an int is a float; a bool is neither)."""
    if kind is bool:
        return isinstance(value, bool)
    if kind is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if kind is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(value, kind)


def coerce(cls: type, name: str, value: Any) -> Any:
    """A JSON value as field `name` of `cls` holds it (lists become typed tuples); InputError
    where it is of another type."""
    kind = field_types(cls)[name]
    element = _element(kind)
    if element is not None:
        if isinstance(value, list | tuple) and all(_is(v, element) for v in value):
            return tuple(element(v) for v in value)
    elif _is(value, kind):
        return kind(value) if kind is float else value
    raise InputError(f"option {name!r}: {value!r} is not of type {type_name(cls, name)}")


def from_values(cls: type, values: dict[str, Any], kind: str) -> Any:
    """An instance of `cls` from JSON values (lists back to typed tuples); InputError naming
    the first key that is not a field, as an unknown `kind` option."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise InputError(f"unknown {kind} option {unknown[0]!r}")
    return cls(**{k: coerce(cls, k, v) for k, v in values.items()})


def parse_text(cls: type, name: str, text: str) -> Any:
    """A field's value from text, e.g. '0.8', 'true', '100,125'; ValueError if it is not one."""
    kind = field_types(cls)[name]
    element = _element(kind)
    if element is not None:
        return tuple(element(v) for v in text.split(",") if v)
    if kind is bool:
        if text.lower() not in _TRUE + _FALSE:
            raise ValueError(text)
        return text.lower() in _TRUE
    return kind(text)


def type_name(cls: type, name: str) -> str:
    """A short name of a field's type for messages ('int', 'float', 'tuple[int, ...]')."""
    kind = field_types(cls)[name]
    return getattr(kind, "__name__", None) if _element(kind) is None else str(kind)


def shown_value(value: Any) -> str:
    """A default as a user types it: lists space-separated, booleans on/off."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, (list, tuple)):
        return " ".join(map(str, value)) if value else "none"
    return "none" if value in ("", None) else str(value)


def default_text(name: str, defaults: dict[str, Any]) -> str:
    """'(default: X)', or '(default: quick X, paper Y)' where the labelled instances differ."""
    values = {label: getattr(obj, name) for label, obj in defaults.items()}
    if len({repr(v) for v in values.values()}) == 1:
        return f"(default: {shown_value(next(iter(values.values())))})"
    each = ", ".join(f"{label} {shown_value(v)}" for label, v in values.items())
    return f"(default: {each})"


def add_flags(
    parser: argparse.ArgumentParser, cls: type, required: Iterable[str] = (),
    skip: Iterable[str] = (), group_titles: dict[str, str] | None = None,
    defaults: dict[str, Any] | None = None,
) -> None:
    """A `--flag` per field of `cls`, each defaulting to None (not given).

    Booleans get `--x/--no-x`, so that an option can switch a preset's value either way; a
    field named as a negation (`no_revisit`) is only switched on. Tuples take a list. With
    `group_titles`, the flags of fields whose metadata names a ``group`` are listed under that
    group's title in the help. Each help ends with the value a flag left out takes: the
    field's default, or, with `defaults` (label → instance, e.g. each preset), each one's
    where they differ. A field's help that already says "default" is left as it is.
    """
    required, skip = set(required), set(skip)
    defaults = defaults or {"": cls()}
    types = field_types(cls)
    groups: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        target: Any = parser
        if group_titles and f.metadata.get("group") in group_titles:
            name = f.metadata["group"]
            if name not in groups:
                groups[name] = parser.add_argument_group(group_titles[name])
            target = groups[name]
        flag = "--" + f.name.replace("_", "-")
        kind, help_text = types[f.name], f.metadata.get("help", "")
        if f.name not in required and "default" not in help_text:
            help_text = f"{help_text} {default_text(f.name, defaults)}".strip()
        if kind is bool:
            action = "store_true" if f.name.startswith("no_") else argparse.BooleanOptionalAction
            target.add_argument(flag, action=action, default=None, help=help_text)
        elif _element(kind) is not None:
            target.add_argument(flag, type=_element(kind), nargs="*", default=None, help=help_text)
        else:
            target.add_argument(flag, type=kind, default=None, choices=f.metadata.get("choices"),
                                required=f.name in required, help=help_text)


def given_values(args: argparse.Namespace, cls: type, skip: Iterable[str] = ()) -> dict[str, Any]:
    """The fields of `cls` given on the command line (flags added by `add_flags`), typed."""
    skip = set(skip)
    out = {}
    for f in dataclasses.fields(cls):
        value = getattr(args, f.name, None)
        if value is not None and f.name not in skip:
            out[f.name] = coerce(cls, f.name, value)
    return out


def parse_assignments(
    items: Iterable[str], cls: type, flag: str, forbidden: Iterable[str] = (),
    renamed: dict[str, str] | None = None, on_renamed: Any = None,
) -> dict[str, Any]:
    """`KEY=VALUE` strings as typed field values; InputError naming `flag` and the item. A
    key `renamed` maps (an old name) is read as its new name, after `on_renamed(old, new)`."""
    names = {f.name for f in dataclasses.fields(cls)} - set(forbidden)
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if renamed and key in renamed:
            if on_renamed is not None:
                on_renamed(key, renamed[key])
            key = renamed[key]
        if not sep or key not in names:
            raise InputError(f"{flag} {item!r}: expected KEY=VALUE with a training option as KEY")
        try:
            out[key] = parse_text(cls, key, value)
        except ValueError:
            raise InputError(
                f"{flag} {item!r}: {value!r} is not a valid {type_name(cls, key)}"
            ) from None
    return out
