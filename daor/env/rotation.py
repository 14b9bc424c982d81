"""The batched active-recognition environment: episodes of rotating a held object.

`RotationEnv` holds the tracks of one split and arm on a device. A batch of episodes is a
tensor of current frames; a step is one gather in the precomputed transition table, so 128
episodes (or 100,000) step in one call with no Python loop over episodes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from daor.common.checks import check_angles
from daor.common.errors import InputError
from daor.common.vocabulary import ARMS, SPLITS
from daor.data.store.tracks import TrackStore, open_store
from daor.env.actions import PAPER_ACTIONS
from daor.env.allowed import or_all_where_none
from daor.env.transitions import frames_of_tracks, transition_table


class RotationEnv:
    """Batched episodes over the tracks of `split` and `arm` (None: both arms).

    `exclude_tracks` leaves tracks out (the validation tracks, from training), and
    `only_tracks` keeps just those of the split and arm (the validation tracks themselves).

    State per episode: the current frame and the frames seen so far. Frames are indexed
    locally (0..num_frames-1); `global_frame` maps them back to the store.
    """

    def __init__(
        self,
        store: str | TrackStore,
        split: str = "train",
        arm: str | None = "left",
        actions: Sequence[float] = PAPER_ACTIONS,
        no_revisit: bool = False,
        device: str | torch.device = "cpu",
        exclude_tracks: Sequence[int] = (),
        only_tracks: Sequence[int] | None = None,
    ) -> None:
        if split not in SPLITS:
            raise InputError(f"unknown split {split!r}, expected one of {list(SPLITS)}")
        if arm is not None and arm not in ARMS:
            raise InputError(f"unknown arm {arm!r}, expected one of {list(ARMS)}")
        actions = check_angles(actions, "actions")
        store = open_store(store)
        a = store.arrays
        chosen = a.track_split == split
        if arm is not None:
            chosen &= a.track_arm == arm
        chosen[np.asarray(exclude_tracks, dtype=np.int64)] = False
        if only_tracks is not None:
            chosen &= np.isin(np.arange(a.num_tracks), np.asarray(only_tracks, dtype=np.int64))
        tracks = np.flatnonzero(chosen)
        if tracks.size == 0:
            raise InputError(f"{store.path}: no tracks for split {split!r} and arm {arm!r}")
        glob = frames_of_tracks(a.frame_track, tracks)
        table = transition_table(a.frame_track[glob], a.frame_angle[glob], actions)

        self.device = torch.device(device)
        self.store_path = store.path
        self.split, self.arm, self.no_revisit = split, arm, no_revisit
        self.actions = tuple(float(x) for x in actions)
        self.class_names = list(a.class_names)
        self.is_image_store = store.is_image_store
        self.global_frame = torch.as_tensor(glob, device=self.device)
        self.next_frame = torch.as_tensor(table, device=self.device)
        self.frame_track = torch.as_tensor(a.frame_track[glob].astype(np.int64), device=self.device)
        self.frame_angle = torch.as_tensor(a.frame_angle[glob], device=self.device)
        self.frame_label = torch.as_tensor(
            a.track_label[a.frame_track[glob]].astype(np.int64), device=self.device
        )
        self.observations = torch.as_tensor(store.observations(glob), device=self.device)
        self.frame = torch.empty(0, dtype=torch.long, device=self.device)
        self.visited = torch.empty(0, 1, dtype=torch.long, device=self.device)

    @property
    def num_frames(self) -> int:
        return int(self.global_frame.shape[0])

    @property
    def num_actions(self) -> int:
        return len(self.actions)

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def batch_size(self) -> int:
        return int(self.frame.shape[0])

    def reset(
        self,
        batch_size: int | None = None,
        generator: torch.Generator | None = None,
        start: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Start episodes at `start` (local frames) or at `batch_size` uniform random frames."""
        if start is None:
            if batch_size is None or batch_size < 1:
                raise InputError(f"batch size must be at least 1, got {batch_size}")
            start = torch.randint(self.num_frames, (batch_size,), generator=generator)
        self.frame = torch.as_tensor(start, dtype=torch.long).to(self.device)
        self.visited = self.frame[:, None].clone()
        return self.frame

    def step(self, actions: torch.Tensor) -> torch.Tensor:
        """Apply one action per episode; return the new current frames."""
        actions = torch.as_tensor(actions, dtype=torch.long, device=self.device)
        self.frame = self.next_frame[self.frame, actions]
        self.visited = torch.cat([self.visited, self.frame[:, None]], dim=1)
        return self.frame

    def candidates(self) -> torch.Tensor:
        """(B, H) the frame each action would lead to from the current frames."""
        return self.next_frame[self.frame]

    def unseen(self) -> torch.Tensor:
        """(B, H) bool: whether each action leads to a frame this episode has not seen."""
        cand = self.candidates()
        return ~(cand[:, :, None] == self.visited[:, None, :]).any(dim=-1)

    def allowed(self) -> torch.Tensor:
        """(B, H) bool: the actions a policy may take.

        All of them normally; in no-revisit mode those leading to unseen frames, or all of
        them where every action leads to a seen frame (the best one is then taken anyway).
        """
        if not self.no_revisit:
            return torch.ones(
                self.batch_size, self.num_actions, dtype=torch.bool, device=self.device
            )
        return or_all_where_none(self.unseen())

    def observe(self) -> torch.Tensor:
        """The current observations: uint8 images (B, H, W, 3) or beliefs (B, C)."""
        return self.observations[self.frame]

    def labels(self) -> torch.Tensor:
        """(B,) the true object label of each episode."""
        return self.frame_label[self.frame]
