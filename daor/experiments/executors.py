"""Run independent jobs one after another, or as Ray tasks (a local Ray, or a cluster)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from daor.common.errors import InputError
from daor.experiments.grid import RunSpec, TrunkSpec, is_finished, run_one, run_trunk

EXECUTORS = ("local", "ray")


def run_local(
    specs: list[RunSpec],
    on_done: Callable[[dict[str, Any]], None],
    progress_factory: Callable[[RunSpec], Any] | None = None,
) -> list[dict[str, Any]]:
    """Each run in this process, in order; a progress bar per training."""
    out = []
    for spec in specs:
        bar, update = progress_factory(spec) if progress_factory else (None, None)
        try:
            summary = run_one(spec, progress=update)
        finally:
            if bar is not None:
                bar.close()
        on_done(summary)
        out.append(summary)
    return out


def _spec_fields(spec_dict: dict[str, Any]) -> dict[str, Any]:
    spec_dict = dict(spec_dict)
    spec_dict["overrides"] = tuple(tuple(x) for x in spec_dict["overrides"])
    if "policies" in spec_dict:
        spec_dict["policies"] = tuple(spec_dict["policies"])
    return spec_dict


def _ray_trunk_task(spec_dict: dict[str, Any]) -> str:
    return str(run_trunk(TrunkSpec(**_spec_fields(spec_dict))))


def _ray_task(spec_dict: dict[str, Any], _trunk: str | None = None) -> dict[str, Any]:
    """One model; `_trunk` is the shared trunk's task, which Ray finishes first."""
    return run_one(RunSpec(**_spec_fields(spec_dict)))


def run_ray(
    specs: list[RunSpec],
    on_done: Callable[[dict[str, Any]], None],
    address: str | None = None,
    cpus_per_run: int = 1,
) -> list[dict[str, Any]]:
    """Each run a Ray task: on a local Ray started here, or on the cluster at `address`.

    Ray workers must be able to import daor and read the store at the same path.
    """
    try:
        import ray
    except ImportError:
        raise InputError("`executor` ray needs Ray: pip install 'daor[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"address": address} if address else {}
        if not address:
            kwargs.update(include_dashboard=False, log_to_driver=False)
        try:
            ray.init(**kwargs)
        except ConnectionError as err:
            raise InputError(f"cannot reach the Ray cluster at {address}: {err}") from None
    try:
        task = ray.remote(num_cpus=cpus_per_run)(_ray_task)
        trunk_task = ray.remote(num_cpus=cpus_per_run)(_ray_trunk_task)
        threads = {s: s.threads or cpus_per_run for s in specs}
        trunks = {}  # each shared trunk one task, which its models' tasks wait for
        for s in specs:
            t = s.trunk
            if t is not None and t not in trunks:
                trunks[t] = trunk_task.remote({**t.to_dict(), "threads": threads[s]})
        pending = {
            task.remote({**s.to_dict(), "threads": threads[s]},
                        None if s.trunk is None else trunks[s.trunk]): s
            for s in specs
        }
        out = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            pending.pop(done[0])
            summary = ray.get(done[0])
            on_done(summary)
            out.append(summary)
        return out
    finally:
        if started_here:
            ray.shutdown()


def run_all(
    specs: list[RunSpec],
    executor: str,
    on_done: Callable[[dict[str, Any]], None],
    address: str | None = None,
    progress_factory: Any = None,
) -> list[dict[str, Any]]:
    """Run every spec with `executor`; finished runs are only read back, not rerun."""
    if executor not in EXECUTORS:
        raise InputError(f"unknown executor {executor!r} (local|ray)")
    todo = [s for s in specs if not is_finished(s)]
    if len(todo) < len(specs):
        print(
            f"{len(specs) - len(todo)} of {len(specs)} runs already finished; skipping them",
            file=sys.stderr,
        )
    if executor == "ray" and todo:
        done = run_ray(todo, on_done, address)
    else:
        done = run_local(todo, on_done, progress_factory)
    rest = [run_one(s) for s in specs if s not in todo]
    return done + rest
