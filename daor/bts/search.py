"""Belief tree search on recorded tracks with known labels (Malmir & Cottrell, IROS 2017).

From a start frame, the tree's nodes are the belief states after each sequence of actions:
the network's fused state (eq. 5-8 or Naive Bayes) after the views the sequence leads to, read
from per-frame beliefs computed once. Edges follow the recorded transition table and the
run's revisit rule. The value of a sequence of D actions is one of:

* ``reward``: eq. 11 summed with γ, Σ_t γ^(t-1) R_t, R_t = ±1 for the label read after step t
  being right; ties (frequent with ±1 rewards) broken by the true label's log posterior,
  summed along the path, scaled by `TIE_BREAK` so that it never outweighs a reward;
* ``posterior``: Σ_t γ^(t-1) log P_t(true label).

Levels are expanded one at a time for a batch of starts. Up to the level where H^k children
still fit, the search is exhaustive; beyond, it keeps the `beam` best nodes of each start by
their value so far (beam search). Every node's value is then backed up from its expanded
children, and its best action is the one to the best child; every action to a child of
that value counts as optimal (`Level.optimal`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from daor.env.allowed import or_all_where_none
from daor.env.reward import correct_label_reward

OBJECTIVES = ("reward", "posterior")
#: Weight of the summed true-label log posterior that breaks ties between reward sums. With
#: log posteriors clamped at `LOG_FLOOR` and D ≤ 10 steps it stays below 0.05, under the
#: smallest difference of two reward sums (2γ^(D-1), 0.77 at γ = 0.9, D = 6).
TIE_BREAK = 1e-4
LOG_FLOOR = -50.0

#: fuse(state, log_belief, action) → (new state, label log posterior): the network's fusion
Fuse = Callable[[torch.Tensor, torch.Tensor, torch.Tensor | None],
               tuple[torch.Tensor, torch.Tensor]]


@dataclass
class Level:
    """The nodes of one level of the searched trees (level 0: the first view of each start)."""

    start: torch.Tensor  # (N,) index of the start each node belongs to
    parent: torch.Tensor  # (N,) node of the previous level (-1 at level 0)
    action: torch.Tensor  # (N,) action that led here (-1 at level 0)
    frame: torch.Tensor  # (N,) local frame seen here
    visited: torch.Tensor  # (N, k + 1) frames seen along the path
    state: torch.Tensor  # (N, S) fused state
    log_posterior: torch.Tensor  # (N, C) label log posterior
    score: torch.Tensor  # (N,) value of the path so far
    allowed: torch.Tensor | None = None  # (N, H) actions allowed here (internal levels)
    value: torch.Tensor | None = None  # (N,) backed-up value of the best continuation
    best: torch.Tensor | None = None  # (N,) action to the best child (-1: none expanded)
    optimal: torch.Tensor | None = None  # (N, H) actions to a child of the best value


@dataclass
class SearchResult:
    levels: list[Level]
    nodes: int  # nodes expanded (levels 1..D)

    @property
    def best_value(self) -> torch.Tensor:
        """(B,) value of the best sequence found from each start."""
        return self.levels[0].value

    def best_sequence(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(actions (B, D), label log posterior after each of the D + 1 views (B, D + 1, C))
        along the best path of each start."""
        node = torch.arange(self.levels[0].start.shape[0])
        actions, posts = [], [self.levels[0].log_posterior]
        for k in range(len(self.levels) - 1):
            here, nxt = self.levels[k], self.levels[k + 1]
            child = best_child(here, nxt)[node]
            actions.append(nxt.action[child])
            posts.append(nxt.log_posterior[child])
            node = child
        return torch.stack(actions, 1), torch.stack(posts, 1)


def step_value(log_posterior: torch.Tensor, labels: torch.Tensor, objective: str) -> torch.Tensor:
    """The value one view adds before discounting: R of eq. 11 (with the tie break) or the
    true label's log posterior."""
    true = log_posterior.gather(1, labels[:, None]).squeeze(1).clamp_min(LOG_FLOOR)
    if objective == "posterior":
        return true
    return correct_label_reward(log_posterior, labels) + TIE_BREAK * true


def beam_width(depth: int, num_actions: int, budget: int) -> int:
    """The largest beam whose search expands at most `budget` nodes per start (at least 1):
    level k has min(H^k, beam · H) nodes."""
    def nodes(beam: int) -> int:
        return sum(min(num_actions**k, beam * num_actions) for k in range(1, depth + 1))

    beam = 1
    while nodes(beam + 1) <= budget and num_actions ** (depth - 1) > beam:
        beam += 1
    return beam


def top_per_start(start: torch.Tensor, score: torch.Tensor, keep: int) -> torch.Tensor:
    """Indices of the `keep` highest-scoring nodes of each start (ties: the node of lower index)."""
    order = torch.argsort(score, descending=True, stable=True)
    order = order[torch.argsort(start[order], stable=True)]
    counts = torch.bincount(start, minlength=int(start.max()) + 1)
    first = torch.cumsum(counts, 0) - counts
    rank = torch.arange(order.shape[0]) - first[start[order]]
    return order[rank < keep].sort().values


def search(
    fuse: Fuse,
    initial_state: torch.Tensor,
    log_beliefs: torch.Tensor,
    next_frame: torch.Tensor,
    labels: torch.Tensor,
    starts: torch.Tensor,
    depth: int,
    gamma: float,
    objective: str = "reward",
    no_revisit: bool = False,
    beam: int | None = None,
) -> SearchResult:
    """Search from each of `starts` (local frames) to `depth` actions.

    `log_beliefs` (N, C) and `labels` (N,) are per local frame, `next_frame` (N, H) the
    transition table, `initial_state` (1, S) the fusion's prior state. `beam` None searches
    exhaustively.
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}, expected one of {list(OBJECTIVES)}")
    b = starts.shape[0]
    state, post = fuse(initial_state.expand(b, *initial_state.shape[1:]), log_beliefs[starts], None)
    root = Level(torch.arange(b), torch.full((b,), -1), torch.full((b,), -1), starts,
                 starts[:, None], state, post, torch.zeros(b))
    levels, nodes = [root], 0
    for k in range(1, depth + 1):
        here = levels[-1]
        cand = next_frame[here.frame]  # (N, H)
        unseen = ~(cand[:, :, None] == here.visited[:, None, :]).any(-1)
        here.allowed = or_all_where_none(unseen) if no_revisit else torch.ones_like(unseen)
        parent, action = torch.nonzero(here.allowed, as_tuple=True)
        frame = cand[parent, action]
        state, post = fuse(here.state[parent], log_beliefs[frame], action)
        start = here.start[parent]
        score = here.score[parent] + gamma ** (k - 1) * step_value(post, labels[starts[start]],
                                                                   objective)
        level = Level(start, parent, action, frame,
                      torch.cat([here.visited[parent], frame[:, None]], 1), state, post, score)
        nodes += int(parent.shape[0])
        if beam is not None and k < depth:
            keep = top_per_start(start, score, beam)
            level = Level(*(getattr(level, f)[keep] for f in
                            ("start", "parent", "action", "frame", "visited", "state",
                             "log_posterior", "score")))
        levels.append(level)
    _back_up(levels)
    return SearchResult(levels, nodes)


def best_child(here: Level, nxt: Level) -> torch.Tensor:
    """(N_here,) the child in `nxt` with the highest backed-up value (ties: the lowest action;
    -1 where no child was kept)."""
    n = here.start.shape[0]
    value = nxt.value
    # the first maximum per parent: children are in (parent, action) order
    best_value = torch.full((n,), -torch.inf).scatter_reduce(0, nxt.parent, value, "amax")
    is_best = value == best_value[nxt.parent]
    index = torch.arange(nxt.parent.shape[0])
    first = torch.full((n,), nxt.parent.shape[0]).scatter_reduce(
        0, nxt.parent[is_best], index[is_best], "amin")
    return torch.where(first < nxt.parent.shape[0], first, torch.full_like(first, -1))


def _back_up(levels: list[Level]) -> None:
    last = levels[-1]
    last.value = last.score
    for k in range(len(levels) - 2, -1, -1):
        here, nxt = levels[k], levels[k + 1]
        child = best_child(here, nxt)
        has = child >= 0
        here.value = torch.where(has, nxt.value[child.clamp_min(0)],
                                 torch.full_like(here.score, -torch.inf))
        here.best = torch.where(has, nxt.action[child.clamp_min(0)], torch.full_like(child, -1))
        # every action as good as the best: with ±1 rewards and saturated posteriors, exact
        # ties are common, and the lowest action id would otherwise look like a preference
        ties = nxt.value == here.value[nxt.parent]
        here.optimal = torch.zeros(here.start.shape[0], here.allowed.shape[1], dtype=torch.bool)
        here.optimal[nxt.parent[ties], nxt.action[ties]] = True
