"""Where evaluations are written in a run directory, and how they are read back."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from daor.common.atomic import write_text_atomic
from daor.common.errors import RunError
from daor.run.directory import TABLE_HORIZON, eval_name, eval_path

__all__ = ["eval_name", "eval_path", "horizon_of", "read_evaluation", "write_evaluation"]


def horizon_of(result: dict[str, Any]) -> int:
    """An evaluation's actions per episode: its `horizon`, or `steps`, the key's older name."""
    return int(result["horizon"] if "horizon" in result else result["steps"])


def write_evaluation(run_dir: Path, result: dict[str, Any]) -> Path:
    """Write RUN/eval/NAME.json (everything) and NAME.csv (accuracy per step), atomically."""
    path = eval_path(run_dir, result["policy"], result["no_revisit"], result["split"],
                     horizon_of(result))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["actions", "accuracy"])
    w.writerows([t, f"{a:.6f}"] for t, a in enumerate(result["accuracy"]))
    write_text_atomic(path.with_suffix(".csv"), buf.getvalue())
    write_text_atomic(path, json.dumps(result, indent=1))
    return path


def read_evaluation(
    run_dir: Path, policy: str, no_revisit: bool, split: str = "test",
    horizon: int = TABLE_HORIZON,
) -> dict[str, Any]:
    """The evaluation written by `write_evaluation`; RunError if there is none."""
    path = eval_path(run_dir, policy, no_revisit, split, horizon)
    if not path.exists():
        raise RunError(f"{run_dir}: no evaluation {path.name}")
    return json.loads(path.read_text())
