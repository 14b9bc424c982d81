"""RUN/summary.json: the results of a run's phases written out, and their schema.

A run's summary is a JSON object. Its keys, each always of the same shape:

- ``recipe``, ``classes``, ``actions``, ``image_shape``, ``store`` (the store's fingerprint,
  daor/data/store/fingerprint.py), ``final`` (the last row of metrics.csv) and ``seconds``: the
  wall time of this session's phases, ``trunk`` (the trunk phase or Algorithm 1), ``folds``
  (the fold trunks), ``values`` (the value phase), ``joint`` (the joint phase), each 0 where
  it ran in an earlier session or not at all, and ``total``;
- one key for each phase that ran, holding its result: ``trunk`` (`TrunkResult`),
  ``algorithm1`` (`Algorithm1Result`), ``out_of_fold`` (`FoldsResult`) and ``joint``
  (`JointResult`); the value phase's
  result (`ValuesResult`) is written at the top level: ``validation_tracks``,
  ``in_fold_accuracy``, ``fitted``, and where they were run ``out_of_fold_accuracy``,
  ``calibration``, ``alpha_fit`` and ``head``.

What each field holds is documented on its dataclass; `summary_problems` checks a summary
against them.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass
from typing import Any

from daor.train.algorithm import Algorithm1Result
from daor.train.joint_phase import JointResult
from daor.train.out_of_fold import FoldsResult
from daor.train.trunk_phase import TrunkResult
from daor.train.value_phase import ValuesResult

#: The keys of ``seconds``: the phases' `timed_as`, and the session.
SECONDS = ("trunk", "folds", "values", "joint", "total")
#: ``seconds`` without ``joint``, as runs of earlier versions wrote it: read as valid.
SECONDS_BEFORE_JOINT = ("trunk", "folds", "values", "total")
#: The phases' results kept under their own key, by phase name.
NESTED = {"trunk": TrunkResult, "algorithm1": Algorithm1Result, "out_of_fold": FoldsResult,
          "joint": JointResult}
#: The phase whose result is written at the top level.
FLAT = ("values", ValuesResult)


@dataclass
class RunSummary:
    """What every run's summary holds beside its phases' results."""

    recipe: str  # two-phase or algorithm1
    classes: list[str]
    actions: list[float]
    image_shape: list[int]
    store: dict[str, Any]
    final: dict[str, float]
    seconds: dict[str, float]  # SECONDS


def summary_of(base: RunSummary, results: dict[str, dict | None]) -> dict[str, Any]:
    """summary.json's object: `base` and the phases' `results` (by phase name; None for a
    phase that had nothing to do), leaving out a result's optional parts (fields whose
    default is None) where they are None."""
    out = dataclasses.asdict(base)
    for name, result in results.items():
        if result is None:
            continue
        cls = FLAT[1] if name == FLAT[0] else NESTED[name]
        kept = {k: v for k, v in result.items() if v is not None or k not in _optional(cls)}
        if name == FLAT[0]:
            out.update(kept)
        else:
            out[name] = kept
    return out


def _optional(cls: type) -> set[str]:
    """The fields of `cls` that are left out where they are None: those of default None."""
    return {f.name for f in dataclasses.fields(cls) if f.default is None}


def summary_problems(summary: dict[str, Any]) -> list[str]:
    """What in `summary` does not follow the schema (empty: it does)."""
    fields = _fields(RunSummary) | _fields(FLAT[1]) | dict(NESTED)
    problems = [f"unknown key {k!r}" for k in summary if k not in fields]
    problems += [f"no {key!r}" for key in _fields(RunSummary) if key not in summary]
    if any(k in summary for k in _fields(FLAT[1])):
        problems += [f"no {key!r}" for key in _fields(FLAT[1])
                     if key not in summary and key not in _optional(FLAT[1])]
    if (isinstance(summary.get("seconds"), dict)
            and set(summary["seconds"]) not in (set(SECONDS), set(SECONDS_BEFORE_JOINT))):
        problems.append(f"seconds holds {sorted(summary['seconds'])}, not {sorted(SECONDS)}")
    for key, value in summary.items():
        if key in fields:
            problems += [f"{key}: {p}" for p in _problems(value, fields[key])]
    return problems


def _fields(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _problems(value: Any, hint: Any) -> list[str]:
    """Where `value` (read from JSON) is not of type `hint`; a dataclass is a JSON object
    with its fields (None fields may be left out)."""
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            return [f"not an object: {value!r}"]
        fields = _fields(hint)
        problems = [f"unknown key {k!r}" for k in value if k not in fields]
        for key, field_hint in fields.items():
            if key in value:
                problems += [f"{key}: {p}" for p in _problems(value[key], field_hint)]
            elif key not in _optional(hint):
                problems.append(f"no {key!r}")
        return problems
    return [] if _admits(value, hint) else [f"{value!r} is not {hint}"]


def _admits(value: Any, hint: Any) -> bool:
    """Whether JSON `value` is of type `hint` (int for float, as JSON writes whole floats)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_admits(value, a) for a in args)
    if hint is type(None):
        return value is None
    if origin is list:
        return isinstance(value, list) and all(_admits(v, args[0]) for v in value)
    if origin is dict:
        return isinstance(value, dict) and all(
            _admits(k, args[0]) and _admits(v, args[1]) for k, v in value.items())
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)
