"""Training metrics: one CSV row per step of the recipe, mirrored to TensorBoard.

The ``iteration`` column counts Algorithm 1's iterations (recipe algorithm1) or the trunk
phase's epochs (recipe two-phase). Every metric, by namespace:

Algorithm 1 (means over the iteration's moves and episodes):

- ``losses/rl``        C_RL, eq. 2: squared error of Q(s_t, a_t) against R + γ max_a Q(s', a)
- ``losses/cl``        C_CL, eq. 1: cross-entropy of the image's belief B_t and the true label
- ``losses/dirichlet_nll``  −log Dir(B_t; α_{y,a}) of each observed belief under the true object
                      and the action performed (eq. 9; the paper's Figure 6). 0 for Naive Bayes
- ``losses/total``     C_RL + C_CL + the Dirichlet NLL (eq. 10 plus the α objective)
- ``train/accuracy``   fraction of moves whose state predicts the right label (before the move's
                      action), with the ε-greedy policy, dropout on
- ``train/reward``     mean correct-label reward R (eq. 11) after each move
- ``train/q_taken``    mean Q(s_t, a_t) of the actions taken
- ``train/unique_frames``  mean number of distinct frames seen per episode (1 … moves + 1)
- ``schedule/epsilon`` ε of the ε-greedy policy
- ``schedule/lr``      learning rate of the network (α has its own, constant)

The trunk phase (one row per epoch):

- ``losses/cl``        mean C_CL over the epoch's (augmented) training frames
- ``trunk/accuracy``   fraction of those frames classified right, while training
- ``trunk/val_nll``    mean NLL of the validation frames' beliefs after the epoch, at the
                      temperature that minimises it (NaN without validation tracks): the
                      model selection's criterion
- ``trunk/val_accuracy``  fraction of validation frames classified right after the epoch
- ``schedule/lr``      the trunk's learning rate at the epoch's last step

``summary.json``, what each phase did, is documented in daor/train/summary.py.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

from daor.common.atomic import write_text_atomic
from daor.run.directory import METRICS_NAME, TENSORBOARD_DIR, read_metrics

ALGORITHM1_METRICS = (
    "losses/total",
    "losses/rl",
    "losses/cl",
    "losses/dirichlet_nll",
    "train/accuracy",
    "train/reward",
    "train/q_taken",
    "train/unique_frames",
    "schedule/epsilon",
    "schedule/lr",
)
TRUNK_METRICS = (
    "losses/cl",
    "trunk/accuracy",
    "trunk/val_nll",
    "trunk/val_accuracy",
    "schedule/lr",
)


class MetricsLog:
    """Appends rows to RUN/metrics.csv and TensorBoard events under RUN/tb.

    On resume from iteration k, rows after k are dropped and TensorBoard purges its events
    after k, so a resumed run's log equals an uninterrupted one's.
    """

    def __init__(self, run_dir: Path, metrics: tuple[str, ...], resume_from: int = 0,
                 tensorboard: bool = True) -> None:
        self.path = Path(run_dir) / METRICS_NAME
        self.metrics = metrics
        columns = ("iteration", *metrics)
        rows = read_metrics(run_dir) if resume_from > 0 else []
        rows = _rows_up_to(rows, resume_from, columns)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, columns, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(self.path, buf.getvalue())
        self._file = open(self.path, "a", newline="")  # noqa: SIM115 (closed in close())
        self._writer = csv.DictWriter(self._file, columns, lineterminator="\n")
        self._tb = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            tb_dir = str(Path(run_dir) / TENSORBOARD_DIR)
            self._tb = SummaryWriter(tb_dir, purge_step=resume_from + 1)

    def log(self, iteration: int, values: dict[str, float]) -> None:
        self._writer.writerow({"iteration": iteration,
                               **{k: f"{values[k]:.9g}" for k in self.metrics}})
        self._file.flush()
        if self._tb is not None:
            for k in self.metrics:
                self._tb.add_scalar(k, values[k], iteration)

    def close(self) -> None:
        self._file.close()
        if self._tb is not None:
            self._tb.close()


def _rows_up_to(rows: list[dict[str, str]], last: int,
                columns: tuple[str, ...]) -> list[dict[str, str]]:
    """The complete rows of iterations 1..`last`, one per iteration, in order.

    A run killed while writing a row leaves a partial last line (perhaps "1" of "12", which
    would read as iteration 1): rows with a missing or non-numeric field are dropped.
    """
    kept: dict[int, dict[str, str]] = {}
    for row in rows:
        if any(row.get(c) in (None, "") for c in columns) or None in row:
            continue
        try:
            iteration = int(row["iteration"])
            [float(row[k]) for k in columns[1:]]
        except ValueError:
            continue
        if 1 <= iteration <= last:
            kept.setdefault(iteration, {c: row[c] for c in columns})
    return [kept[i] for i in sorted(kept)]
