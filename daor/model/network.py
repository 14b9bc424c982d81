"""The whole network of Figure 2: visual trunk → belief fusion → action values.

A step takes the current observation and the previous state and returns the new state, the
image's belief and features, the label posterior and the action values. For belief stores
(the GERMS authors' earlier set-up) the trunk is skipped: the stored belief is the image's
belief and also its feature vector.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import torch
from torch import nn

from daor.common.vocabulary import DIRICHLET_ENCODING, ENCODINGS
from daor.model.action_head import ActionEnsemble, ActionHead
from daor.model.dirichlet import DirichletFusion, floored_log
from daor.model.naive_bayes import NaiveBayesFusion
from daor.model.trunk import FEATURE_DIM, VisualTrunk, preprocess

#: Images per forward pass where many go through the trunk without a gradient: on CPU, 128
#: runs about 1.8 times as fast as 512, whose maps no longer fit the caches (docs/performance.md).
FORWARD_BATCH = 128


@dataclass
class Step:
    """What the network computes for one observation."""

    state: torch.Tensor  # the fused state s_t
    log_belief: torch.Tensor  # (B, C) log B_t of the latest observation alone
    logits: torch.Tensor | None  # (B, C) the trunk's logits (None for belief stores)
    features: torch.Tensor  # (B, F) the latest observation's features
    label_log_posterior: torch.Tensor  # (B, C) log P(O | all observations so far)
    q: torch.Tensor  # (B, H) action values Q(s_t, ·)


def weights_digest(module: nn.Module) -> str:
    """SHA-256 of a module's weights (names, dtypes, shapes and bytes, in name order): what a
    file made from them (kept trunk outputs, an ONNX export) records, to be checked against."""
    h = hashlib.sha256()
    for name, value in sorted(module.state_dict().items()):
        t = value.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


class DAORNetwork(nn.Module):
    """Joint label and action prediction (Malmir et al. 2016).

    `image_size` None means a belief store: observations are (B, C) beliefs, not images.
    """

    def __init__(
        self,
        num_classes: int,
        num_actions: int,
        encoding: str = DIRICHLET_ENCODING,
        image_size: int | None = 64,
        dropout: float = 0.5,
        head_members: int = 1,
    ) -> None:
        super().__init__()
        #: what rebuilds this network: saved with its weights (`daor.run.checkpoint`)
        self.constructor_args = {"num_classes": num_classes, "num_actions": num_actions,
                                 "encoding": encoding, "image_size": image_size,
                                 "dropout": dropout}
        if head_members != 1:  # the paper's one head needs no such argument
            self.constructor_args["head_members"] = head_members
        if encoding not in ENCODINGS:
            raise ValueError(f"unknown encoding {encoding!r}, expected one of {list(ENCODINGS)}")
        self.num_classes, self.num_actions, self.encoding = num_classes, num_actions, encoding
        self.trunk = None if image_size is None else VisualTrunk(num_classes, image_size, dropout)
        fusion_cls = DirichletFusion if encoding == DIRICHLET_ENCODING else NaiveBayesFusion
        self.fusion = fusion_cls(num_classes, num_actions)
        feature_dim = FEATURE_DIM if self.trunk is not None else num_classes
        self.feature_dim = feature_dim
        self.head: ActionHead | ActionEnsemble = self._new_head(head_members)
        # B_t = softmax(logits / T): T = 1 is the paper's belief; a temperature fitted on
        # validation tracks makes the beliefs calibrated (daor/model/calibration.py)
        self.register_buffer("temperature", torch.ones(()))

    def scores(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """Observation → (unscaled class scores, logits or None, features).

        The scores are the trunk's logits, or a belief store's floored log beliefs.
        """
        if self.trunk is None:
            belief = obs.float()
            belief = belief / belief.sum(-1, keepdim=True)
            return floored_log(belief.log()), None, belief
        features, logits = self.trunk(preprocess(obs))
        return logits, logits, features

    def perceive(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """Observation → (log belief, logits or None, features)."""
        scores, logits, features = self.scores(obs)
        return self.log_beliefs(scores), logits, features

    def log_beliefs(self, scores: torch.Tensor) -> torch.Tensor:
        """log B = log softmax(scores / T): unscaled scores to the beliefs the network fuses."""
        return torch.log_softmax(scores / self.temperature, dim=-1)

    @torch.no_grad()
    def perceive_frames(
        self, observations: torch.Tensor, batch: int = FORWARD_BATCH
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log beliefs (N, C), unscaled scores (N, C), features (N, F)) of every observation,
        in eval mode: the visual part depends only on the frame, so these can be reused."""
        self.eval()
        parts = [self.scores(observations[lo : lo + batch]) for lo in range(0, len(observations),
                                                                            batch)]
        scores = torch.cat([p[0] for p in parts])
        features = torch.cat([p[2] for p in parts])
        return self.log_beliefs(scores), scores, features

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):  # type: ignore[override]
        """As nn.Module's; weights saved before the temperature existed load with T = 1."""
        state_dict = dict(state_dict)
        state_dict.setdefault("temperature", torch.ones(()))
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    def initial_state(self, batch_size: int, device: torch.device | str = "cpu") -> torch.Tensor:
        return self.fusion.initial_state(batch_size, device)

    def step(self, obs: torch.Tensor, state: torch.Tensor, action: torch.Tensor | None) -> Step:
        """Fuse `obs`, reached by `action` (None for the first view), into `state`."""
        log_belief, logits, features = self.perceive(obs)
        return self.step_from_belief(log_belief, logits, features, state, action)

    def step_from_belief(
        self,
        log_belief: torch.Tensor,
        logits: torch.Tensor | None,
        features: torch.Tensor,
        state: torch.Tensor,
        action: torch.Tensor | None,
    ) -> Step:
        """The part of `step` after the trunk; evaluation reuses per-frame trunk outputs."""
        new_state = self.fusion.update(state, log_belief, action)
        q = self.head(self.fusion.action_input(new_state), features)
        return Step(
            new_state, log_belief, logits, features, self.fusion.label_log_posterior(new_state), q
        )

    def _new_head(self, members: int) -> ActionHead | ActionEnsemble:
        """The paper's one head, or an ensemble of `members` heads, freshly drawn."""
        if members == 1:
            return ActionHead(self.fusion.state_dim, self.feature_dim, self.num_actions)
        return ActionEnsemble(self.fusion.state_dim, self.feature_dim, self.num_actions, members)

    def replace_head(self, members: int) -> None:
        """A fresh head of `members` members in place of the current one (the value phase
        trains it, `daor/train/value_phase.py`); recorded in the arguments saved with the
        weights."""
        self.head = self._new_head(members).to(self.temperature.device)
        self.constructor_args.pop("head_members", None)
        if members != 1:
            self.constructor_args["head_members"] = members

    @property
    def head_members(self) -> int:
        """How many heads value the actions (1: the paper's network)."""
        return self.head.members if isinstance(self.head, ActionEnsemble) else 1

    def visual_parameters(self) -> list[nn.Parameter]:
        """Conv1-3, ReLU1-2, Softmax: trained on C_RL + C_CL."""
        return [] if self.trunk is None else list(self.trunk.parameters())

    def action_parameters(self) -> list[nn.Parameter]:
        """ReLU3, ReLU4, LU: trained on C_RL."""
        return list(self.head.parameters())

    def belief_parameters(self) -> list[nn.Parameter]:
        """The Dirichlet α (none for Naive Bayes): trained on the likelihood of eq. 9."""
        return list(self.fusion.parameters())
