"""Which camera images become views, and at what wrist angle: the ROS node's logic, free of
ROS (plain pytest tests it, `tests/test_pairing.py`).

Each image is paired with the joint state nearest in time, within `tolerance` seconds. An
image that comes before its state waits for it, in order, up to `WAITING_IMAGES` of them: two
topics are not delivered in order. A state that comes late goes to its place. A view is fused
once: an image with the stamp of the last view is a repeat (a view published again while it
waits for its command), and one older than it is stale. With `settle` > 0, for a camera that
streams, an image is a view only once the wrist has been still (within `STILL` radians) for
`settle` seconds after the last view, and has moved from that view's angle, unless the last
decision asked for no move (a turn clipped at the joint's end).

Stamps are integer nanoseconds; the caller checks them (`stamp_refusal`) before they come here.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import dataclass
from typing import Any, NamedTuple

JOINT_HISTORY = 256  # joint states kept for pairing
WAITING_IMAGES = 8  # images kept, in order, while their joint state is on its way
STILL = 0.01  # radians: a wrist that moves less than this over `settle` seconds is still
#: Seconds a message's stamp may lie ahead of the receiver's clock (clocks of two machines
#: differ): one further ahead, or unstamped (0), is never paired, lest it stall pairing.
FUTURE_STAMP = 5.0


#: The kinds of `Refusal` of a stamp.
UNSTAMPED, AHEAD = "unstamped", "ahead"


class Refusal(NamedTuple):
    """Why a message is never paired: its `kind` (a constant, for one log line per kind) and
    `why`, in words for that line."""

    kind: str
    why: str


def stamp_refusal(ns: int, now_ns: int) -> Refusal | None:
    """Why a message stamped `ns` cannot be paired at `now_ns`, UNSTAMPED or AHEAD (None:
    it can)."""
    if ns <= 0:
        return Refusal(UNSTAMPED, "no stamp (0)")
    ahead = (ns - now_ns) / 1e9
    if ahead > FUTURE_STAMP:
        return Refusal(AHEAD, f"a stamp {ahead:.0f} s ahead of this node's clock")
    return None


def bad_stamp(ns: int, now_ns: int) -> str | None:
    """Why a message stamped `ns` cannot be paired at `now_ns`, in words (None: it can)."""
    refusal = stamp_refusal(ns, now_ns)
    return None if refusal is None else refusal.why


@dataclass(frozen=True)
class Outcome:
    """What became of one image: `kind` is "view" (fuse it at `angle`), "repeat" (the last
    view again: answer with the last command), "stale" (older than the last view), "skipped"
    (no joint state within the tolerance will come: a later state is already past it),
    "dropped" (pushed out of the waiting queue by newer images before its state came: the
    receiver is behind), "reset" (still waiting at a reset: a view of the last object) or
    "moving" (a frame of a stream that is no view)."""

    kind: str
    image: Any
    ns: int
    angle: float | None = None


class ViewPairing:
    """Images paired with wrist angles, and which of them are views (the module docstring)."""

    def __init__(self, tolerance: float, settle: float = 0.0) -> None:
        self.tolerance_ns = tolerance * 1e9
        self.settle = settle
        self.joints: deque[tuple[int, float]] = deque(maxlen=JOINT_HISTORY)
        self.waiting: deque[tuple[int, Any]] = deque()
        self.fused_ns = -1  # the stamp of the last view since `reset`
        self.fused_angle = 0.0  # and its wrist angle
        self.target: float | None = None  # the angle the last decision turns to

    def reset(self) -> list[Outcome]:
        """A new object: the waiting images (views of the last one) are not fused."""
        skipped = [Outcome("reset", image, ns) for ns, image in self.waiting]
        self.waiting.clear()
        self.fused_ns, self.target = -1, None
        return skipped

    def add_state(self, ns: int, angle: float) -> list[Outcome]:
        """A joint state; what became of the images it lets through."""
        state = (ns, angle)
        if not self.joints or ns >= self.joints[-1][0]:
            self.joints.append(state)
        else:  # a state that comes late goes to its place: `angle_at` searches by time
            if len(self.joints) == self.joints.maxlen:
                self.joints.popleft()
            self.joints.insert(bisect.bisect_right([t for t, _ in self.joints], ns), state)
        return self.drain()

    def add_image(self, ns: int, image: Any) -> list[Outcome]:
        """An image stamped `ns`; what became of it and of those waiting before it."""
        self.waiting.append((ns, image))
        return self.drain()

    def decided(self, target: float) -> None:
        """The decision on the last view turns the wrist to `target` (for `settled`)."""
        self.target = target

    def angle_at(self, ns: int) -> float | None:
        """The angle of the joint state nearest to `ns`, within the tolerance."""
        if not self.joints:
            return None
        times = [t for t, _ in self.joints]
        i = bisect.bisect_left(times, ns)
        near = min((j for j in (i - 1, i) if 0 <= j < len(times)),
                   key=lambda j: abs(times[j] - ns))
        if abs(times[near] - ns) > self.tolerance_ns:
            return None
        return self.joints[near][1]

    def drain(self) -> list[Outcome]:
        """The waiting images in order, each once a joint state lies within the tolerance; one
        whose state can no longer come (a later state is already past it) is skipped, and the
        oldest is dropped where more than `WAITING_IMAGES` wait."""
        out = []
        while self.waiting:
            ns, image = self.waiting[0]
            if ns <= self.fused_ns:
                self.waiting.popleft()
                out.append(Outcome("repeat" if ns == self.fused_ns else "stale", image, ns))
                continue
            angle = self.angle_at(ns)
            if angle is None:
                passed = bool(self.joints) and self.joints[-1][0] > ns + self.tolerance_ns
                if not passed and len(self.waiting) <= WAITING_IMAGES:
                    break
                self.waiting.popleft()
                out.append(Outcome("skipped" if passed else "dropped", image, ns))
                continue
            self.waiting.popleft()
            if self.settle > 0 and not self.settled(ns, angle):
                out.append(Outcome("moving", image, ns, angle))
                continue
            self.fused_ns, self.fused_angle = ns, angle
            out.append(Outcome("view", image, ns, angle))
        return out

    def settle_outlasts_history(self, ns: int) -> bool:
        """Whether `settle` reaches back past every joint state kept (no image can be a view)."""
        start = ns - int(self.settle * 1e9)
        return (len(self.joints) == self.joints.maxlen
                and bisect.bisect_right([t for t, _ in self.joints], start) == 0)

    def settled(self, ns: int, angle: float) -> bool:
        """Whether an image at `ns` is the next view of a stream: the wrist still for `settle`
        seconds, all after the last view, at a new angle unless no move was asked for."""
        start = ns - int(self.settle * 1e9)
        times = [t for t, _ in self.joints]
        first = bisect.bisect_right(times, start) - 1  # the state in force at `start`
        if start <= self.fused_ns or first < 0:
            return False
        window = [a for _, a in list(self.joints)[first:bisect.bisect_right(times, ns)]]
        if max(window) - min(window) > STILL:
            return False
        stay = self.target is None or abs(self.target - self.fused_angle) <= STILL
        return stay or abs(angle - self.fused_angle) > STILL
