"""The architecture: layers import only downward, one module names each file of a run and
each policy, and a run's config and summary read without torch."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "daor"
#: The chain, lowest first: the package root and what every layer shares (`daor.common`) below
#: all; a run's files (`daor.run`) between the network and training, which writes them, and
#: everything that reads them; the robot API beside evaluation.
LAYERS = (
    ("daor", "daor.common"),
    ("daor.data",),
    ("daor.env",),
    ("daor.model",),
    ("daor.policies",),
    ("daor.run",),
    ("daor.train",),
    ("daor.bts",),
    ("daor.evaluation", "daor.recognizer"),
    ("daor.ros",),
    ("daor.experiments",),
    ("daor.report",),
    ("daor.cli",),
)


def _module(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _rank(module: str) -> int:
    best = None
    for rank, prefixes in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and prefix != "daor":
                best = rank
    if best is None and module == "daor":
        return 0
    assert best is not None, f"{module} is in no layer"
    return best


def _imports(path: Path) -> set[str]:
    """Every daor module `path` imports, at the top or inside a function."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "daor"}
        elif (isinstance(node, ast.ImportFrom) and node.module and node.level == 0
              and node.module.split(".")[0] == "daor"):
            out.add(node.module)
    return out


def test_no_module_imports_from_a_later_layer() -> None:
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        source = _module(path)
        for target in _imports(path):
            if _rank(target) > _rank(source):
                upward.append(f"{source} imports {target}")
    assert not upward, "\n".join(upward)



#: The data package's rooms and what each may import of the others: the store below all;
#: the simulator and the analyses read only the store; the importers also use the analyses
#: (COIL-100's single-view baseline is the thumbnail 1-NN).
DATA_ROOMS = {
    "daor.data.store": {"daor.data.store"},
    "daor.data.sim": {"daor.data.store", "daor.data.sim"},
    "daor.data.analyses": {"daor.data.store", "daor.data.analyses"},
    "daor.data.importers": {"daor.data.store", "daor.data.analyses", "daor.data.importers"},
}


def _room(module: str) -> str | None:
    return next((r for r in DATA_ROOMS if module == r or module.startswith(r + ".")), None)


def test_the_data_package_has_its_rooms_and_each_imports_only_below_it() -> None:
    loose = [p.name for p in (PACKAGE / "data").glob("*.py") if p.name != "__init__.py"]
    assert not loose, f"modules outside the data package's rooms: {loose}"
    crossing = []
    for path in sorted((PACKAGE / "data").rglob("*.py")):
        source = _room(_module(path))
        for target in _imports(path):
            room = _room(target)
            if source and target.startswith("daor.data") and room not in DATA_ROOMS[source]:
                crossing.append(f"{_module(path)} imports {target}")
    assert not crossing, "\n".join(crossing)


def test_no_module_lies_loose_at_the_package_root() -> None:
    """The root holds the package's own `__init__` and the robot API, nothing shared."""
    assert sorted(p.name for p in PACKAGE.glob("*.py")) == ["__init__.py", "recognizer.py"]


def test_readers_of_a_run_import_nothing_from_training() -> None:
    """Belief tree search, evaluation, the robot API, the ROS node and the report read a run
    through `daor.run`; only what trains imports `daor.train`."""
    readers = ("daor.bts", "daor.evaluation", "daor.recognizer", "daor.ros", "daor.report")
    found = [f"{_module(p)} imports {t}" for p in sorted(PACKAGE.rglob("*.py"))
             if _module(p).startswith(readers)
             for t in _imports(p) if t == "daor.train" or t.startswith("daor.train.")]
    assert not found, "\n".join(found)


def test_no_import_circle() -> None:
    """No module imports, at the top or inside a function, one that imports it back, however
    far round (the strongly connected components of the import graph are single modules)."""
    modules = {_module(p): p for p in PACKAGE.rglob("*.py")}
    graph = {m: {t for t in _imports(p) if t in modules and t != m} for m, p in modules.items()}
    reach: dict[str, set[str]] = {}

    def reached(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in graph[todo.pop()] - seen:
                seen.add(nxt)
                todo.append(nxt)
        return seen

    for m in graph:
        reach[m] = reached(m)
    circles = sorted(f"{a} <-> {b}" for a in graph for b in reach[a] if a < b and a in reach[b])
    assert not circles, "\n".join(circles)

def _literals(path: Path) -> set[str]:
    """String constants of a module, except docstrings and the program's name (`prog=`)."""
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr):
            skip.add(id(body[0].value))
        if isinstance(node, ast.keyword) and node.arg == "prog":
            skip.add(id(node.value))
    return {n.value for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in skip}


def test_file_and_policy_names_are_spelled_in_one_module_each() -> None:
    homes = {
        "daor/run/directory.py": {"config.json", "summary.json", "metrics.csv", "checkpoint.pt",
                                  "model.safetensors", "eval", "tb",
                                  "search.safetensors", "policy.safetensors"},
        "daor/experiments/directory.py": {"experiment.json", "results.csv", "table.md"},
        "daor/common/vocabulary.py": {"daor", "random", "sequential", "infogain", "oracle", "bts"},
    }
    for path in sorted(PACKAGE.rglob("*.py")):
        name = str(path.relative_to(PACKAGE.parent))
        found = _literals(path)
        for home, words in homes.items():
            if name != home:
                assert not found & words, f"{name} spells {sorted(found & words)} ({home})"
            else:
                assert words <= found


def test_reading_a_run_and_an_experiment_imports_no_torch(tmp_path: Path) -> None:
    from safetensors.numpy import save_file

    from daor.run.config import preset

    run = tmp_path / "exp" / "runs" / "DN-left-s0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(preset("quick", data="../../../s.h5", out=str(run),
                                                   no_revisit=True).to_json())
    (run / "summary.json").write_text(json.dumps({"classes": ["a", "b"], "actions": [1.0],
                                                  "image_shape": [64, 64, 3]}))
    (run / "metrics.csv").write_text("iteration,x\n1,0.5\n")
    args = {"num_classes": 2, "num_actions": 1, "encoding": "dirichlet", "image_size": 64,
            "dropout": 0.5}
    save_file({"w": np.zeros(1, np.float32)}, str(run / "model.safetensors"),
              metadata={"network": json.dumps(args)})
    (run / "eval").mkdir()
    (run / "eval" / "daor-norevisit-test.json").write_text(json.dumps(
        {"policy": "daor", "no_revisit": True, "split": "test", "accuracy": [0.5, 0.6]}))
    code = f"""
import sys
from daor.run.directory import network_args, read_config, read_metrics, read_summary
from daor.report.experiment import Experiment
run = {str(run)!r}
assert read_config(run).data == {str(tmp_path / "s.h5")!r}, read_config(run).data
assert read_summary(run)["classes"] == ["a", "b"] and read_metrics(run)[0]["x"] == "0.5"
assert network_args(run) == {args!r}
assert Experiment.load({str(tmp_path / "exp")!r}).summaries[0]["daor"] == [0.5, 0.6]
assert "torch" not in sys.modules, "torch was imported"
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@pytest.mark.slow
def test_the_core_imports_and_says_which_extra_without_pybullet(tmp_path: Path) -> None:
    """pybullet is the `sim` extra: every module of daor imports without it, and a command
    that needs the simulator says in one line which extra to install, writing nothing."""
    modules = sorted(_module(p) for p in PACKAGE.rglob("*.py") if p.name != "__main__.py")
    code = f"""
import importlib, sys
sys.modules["pybullet"] = sys.modules["pybullet_data"] = None  # as if not installed
for name in {modules!r}:
    try:
        importlib.import_module(name)
    except ModuleNotFoundError as err:  # another extra (ROS 2, ONNX) may be missing here
        if err.name.split(".")[0] in ("pybullet", "pybullet_data"):
            raise
assert sys.modules["pybullet"] is None
from daor.cli import main
sys.exit(main(["data", "sim", "s.h5", "--preset", "tiny"]))
"""
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == ['daor: error: the simulator needs pybullet: '
                                                'pip install "daor[sim]"'], done.stderr
    assert list(tmp_path.iterdir()) == []
