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

A policy that cannot see the next frame cannot beat "per class" by much where the frames'
nuisances are drawn per frame (the simulator's occluder), so the gap from random to the
oracle is not the headroom of a learned policy (docs/simulator.md).
"""

from __future__ import annotations

import torch

from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import look_ahead
from daor.model.network import DAORNetwork
from daor.policies.base import LookAhead, Situation
from daor.policies.infogain import angle_bins
from daor.policies.simple import GreedyPolicy, OracleLookahead
from daor.vocabulary import ORACLE, RANDOM

PLACE_BINS = 12
"""Parts of the joint range that "per place" tells apart."""


def cross_fitted_best(value: torch.Tensor, groups: torch.Tensor) -> float:
    """Mean of `value` (N, H) when each group takes the action best on its other half of the
    rows (even rows choose for odd rows and odd for even); a half with no other half to learn
    from takes the mean over actions."""
    even = torch.arange(len(groups), device=groups.device) % 2 == 0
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
) -> dict[str, float]:
    """Accuracy after one move (fractions) from `right` (N, H): whether action a from start i
    is read right; `allowed` (N, H); `labels` (N,); `chosen` and `oracle` (N,) the actions of
    a policy and of the oracle; `places` (N,) the group of "per place" (left out if None).

    A fixed or per-class action that is not allowed from a start counts as a random allowed
    one there.
    """
    right, allowed = right.float(), allowed.bool()
    expected = (right * allowed).sum(1) / allowed.sum(1)
    value = torch.where(allowed, right, expected[:, None])  # (N, H) what each action gets
    per_class = sum(value[labels == k].sum(0).max() for k in labels.unique())
    return {
        RANDOM: float(expected.mean()),
        "chosen": float(right.gather(1, chosen[:, None]).mean()),
        ORACLE: float(right.gather(1, oracle[:, None]).mean()),
        "best_fixed": float(value.mean(0).max()),
        "best_per_class": float(per_class / len(labels)),
        **({} if places is None else {"best_per_place": cross_fitted_best(value, places)}),
    }


@torch.no_grad()
def model_ceilings(
    net: DAORNetwork, env: RotationEnv, log_beliefs: torch.Tensor, features: torch.Tensor,
) -> dict[str, float]:
    """`ceilings_of_one_move` of `net` from every frame of `env`, with the actions of the
    evaluator's DAOR policy and oracle, places by track and twelfth of the joint range, and
    the single-view accuracy ("single")."""
    n = env.num_frames
    env.reset(start=torch.arange(n, device=env.device))
    labels = env.labels()
    first = net.step_from_belief(log_beliefs[env.frame], None, features[env.frame],
                                 net.initial_state(n, env.device), None)
    candidates = env.candidates()
    posteriors = look_ahead(net, log_beliefs, features, candidates, first.state)
    situation = Situation(0, first.q, env.allowed(), first.label_log_posterior, env.frame,
                          candidates, labels, torch.Generator(), LookAhead(lambda: posteriors))
    right = posteriors.argmax(-1) == labels[:, None]
    low, high = float(env.frame_angle.min()), float(env.frame_angle.max())
    places = env.frame_track * PLACE_BINS + angle_bins(env.frame_angle, low, high, PLACE_BINS)
    single = float((first.label_log_posterior.argmax(-1) == labels).float().mean())
    return {"single": single, **ceilings_of_one_move(
        right, situation.allowed, labels, GreedyPolicy().act(situation),
        OracleLookahead().act(situation), places)}
