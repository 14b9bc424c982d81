"""How much can choosing the first action gain? Ceilings of one move, from random to the oracle.

From every test frame, each allowed action leads to a frame that the model then reads right
or wrong. Averaged over start frames this gives, for one move:

- random: the mean over the allowed actions (what a random policy gets in expectation);
- chosen: the action a policy picked (the learned head's greedy action);
- best fixed action: one action for every start, the best in hindsight (knows nothing);
- best action per class: one action per true class, the best in hindsight. It knows the label
  but not the frame: an upper bound for a policy that can tell the object's class, and not
  where on the track the next frame is clean;
- best action per place, cross-fitted: one action per track and twelfth of the joint range,
  chosen on every other start frame and scored on the rest (and the other way round). It
  knows the object, its grasp and where on the turn it is, everything but the frame's own
  draw; fitting on other frames keeps the frames' luck out of it.
- oracle: the evaluator's one-step oracle (`OracleLookahead`): from each start, the action
  whose next state gives the true label the highest posterior (knows the label and the next
  frame).

"Per place" is fitted on frames of the very track it is scored on: where a nuisance lasts
several frames (`occlusion_frames` > 1) the fit frames share it with the scored ones, and the
rule learns the track's luck. The rules *across tracks* are what a policy could learn and
carry to a new track: each maps what it may know before the move to one action, fitted on
alternate tracks of every class and scored on the others (and the other way round):

- across tracks by class: the true class (an upper bound of the family below);
- across tracks by belief: the class the first belief names;
- across tracks by angle: the joint angle, in twelfths of the range (a robot knows it);
- across tracks by belief and angle: the named class and the third of the range (the
  simulator's three mark spots face the camera at the start, the middle and the end).

A policy that cannot see the next frame cannot beat "per class" by much where the frames'
nuisances are drawn per frame (the simulator's occluder), so the gap from random to the
oracle is not the headroom of a learned policy (docs/simulator.md).
"""

from __future__ import annotations

import torch

from daor.common.vocabulary import ORACLE, RANDOM
from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import look_ahead
from daor.model.network import DAORNetwork
from daor.policies.base import LookAhead, Situation
from daor.policies.infogain import angle_bins
from daor.policies.simple import GreedyPolicy, OracleLookahead

PLACE_BINS = 12
"""Parts of the joint range that "per place" and "by angle" tell apart."""

SPOT_BINS = 3
"""Parts of the joint range that "by belief and angle" tells apart."""


def alternate_tracks(frame_track: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """(N,) bool: True on the frames of every other track of each class (in track order),
    so that the two folds share every class and no track."""
    tracks, first = torch.unique(frame_track, return_inverse=True)
    track_label = torch.zeros_like(tracks).scatter_(0, first, labels.to(tracks.dtype))
    order = torch.sort(track_label, stable=True).indices
    counts = torch.bincount(track_label)
    starts = counts.cumsum(0) - counts
    rank = torch.empty_like(tracks)
    rank[order] = torch.arange(len(tracks), device=tracks.device) - starts[track_label[order]]
    return (rank % 2 == 0)[first]


def cross_fitted_best(
    value: torch.Tensor, groups: torch.Tensor, fold: torch.Tensor | None = None
) -> float:
    """Mean of `value` (N, H) when each group takes the action best on its rows of the other
    fold (`fold` (N,) bool; default: even rows choose for odd rows and odd for even); a group
    with no rows in the other fold to learn from takes the mean over actions."""
    even = torch.arange(len(groups), device=groups.device) % 2 == 0 if fold is None else fold
    total = value.new_zeros(())
    for k in groups.unique():
        rows = groups == k
        for fit, use in ((rows & even, rows & ~even), (rows & ~even, rows & even)):
            if not use.any():
                continue
            if fit.any():
                total = total + value[use][:, value[fit].mean(0).argmax()].sum()
            else:
                total = total + value[use].mean(1).sum()
    return float(total / len(groups))


def ceilings_of_one_move(
    right: torch.Tensor, allowed: torch.Tensor, labels: torch.Tensor, chosen: torch.Tensor,
    oracle: torch.Tensor, places: torch.Tensor | None = None,
    across: dict[str, torch.Tensor] | None = None, fold: torch.Tensor | None = None,
) -> dict[str, float]:
    """Accuracy after one move (fractions) from `right` (N, H): whether action a from start i
    is read right; `allowed` (N, H); `labels` (N,); `chosen` and `oracle` (N,) the actions of
    a policy and of the oracle; `places` (N,) the group of "per place" (left out if None);
    `across` names groups (N,) each fitted on one `fold` (N,) and scored on the other
    ("across_tracks_<name>"; NaN unless both folds hold frames, as where every class has a
    single test track).

    A fixed or per-class action that is not allowed from a start counts as a random allowed
    one there.
    """
    right, allowed = right.float(), allowed.bool()
    expected = (right * allowed).sum(1) / allowed.sum(1)
    value = torch.where(allowed, right, expected[:, None])  # (N, H) what each action gets
    per_class = sum(value[labels == k].sum(0).max() for k in labels.unique())
    two_folds = fold is not None and bool(fold.any()) and not bool(fold.all())
    return {
        RANDOM: float(expected.mean()),
        "chosen": float(right.gather(1, chosen[:, None]).mean()),
        ORACLE: float(right.gather(1, oracle[:, None]).mean()),
        "best_fixed": float(value.mean(0).max()),
        "best_per_class": float(per_class / len(labels)),
        **({} if places is None else {"best_per_place": cross_fitted_best(value, places)}),
        **{f"across_tracks_{name}": cross_fitted_best(value, groups, fold) if two_folds
           else float("nan") for name, groups in (across or {}).items()},
    }


@torch.no_grad()
def model_ceilings(
    net: DAORNetwork, env: RotationEnv, log_beliefs: torch.Tensor, features: torch.Tensor,
) -> dict[str, float]:
    """`ceilings_of_one_move` of `net` from every frame of `env`, with the actions of the
    evaluator's DAOR policy and oracle, places by track and twelfth of the joint range, the
    rules across alternate tracks, and the single-view accuracy ("single")."""
    n = env.num_frames
    env.reset(start=torch.arange(n, device=env.device))
    labels = env.labels()
    first = net.step_from_belief(log_beliefs[env.frame], None, features[env.frame],
                                 net.initial_state(n, env.device), None)
    candidates = env.candidates()
    posteriors = look_ahead(net, log_beliefs, candidates, first.state)
    situation = Situation(t=0, q=first.q, allowed=env.allowed(),
                          label_log_posterior=first.label_log_posterior, current=env.frame,
                          candidates=candidates, labels=labels, generator=torch.Generator(),
                          look_ahead=LookAhead(lambda: posteriors))
    right = posteriors.argmax(-1) == labels[:, None]
    low, high = float(env.frame_angle.min()), float(env.frame_angle.max())
    angle = angle_bins(env.frame_angle, low, high, PLACE_BINS)
    places = env.frame_track * PLACE_BINS + angle
    named = first.label_log_posterior.argmax(-1)
    across = {
        "by_class": labels,
        "by_belief": named,
        "by_angle": angle,
        "by_belief_and_angle": named * SPOT_BINS + angle_bins(env.frame_angle, low, high,
                                                             SPOT_BINS),
    }
    single = float((named == labels).float().mean())
    return {"single": single, **ceilings_of_one_move(
        right, situation.allowed, labels, GreedyPolicy().act(situation),
        OracleLookahead().act(situation), places, across,
        alternate_tracks(env.frame_track, labels))}
