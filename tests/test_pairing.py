"""Which images become views, and at what wrist angle (`daor/ros/pairing.py`), without ROS:
known answers for pairing within the tolerance, late states, the waiting queue, repeats and
a streaming camera that must settle."""

from __future__ import annotations

from daor.ros.pairing import FUTURE_STAMP, JOINT_HISTORY, WAITING_IMAGES, ViewPairing, bad_stamp

S = 10**9  # a second in nanoseconds


def kinds(outcomes) -> list[tuple[str, str, float | None]]:
    return [(o.kind, o.image, o.angle) for o in outcomes]


def test_an_image_takes_the_angle_of_the_nearest_state_within_the_tolerance() -> None:
    p = ViewPairing(tolerance=0.05)
    assert p.add_state(10 * S, 0.1) == [] and p.add_state(11 * S, 0.2) == []
    assert kinds(p.add_image(int(10.96 * S), "a")) == [("view", "a", 0.2)]
    assert kinds(p.add_image(int(11.04 * S), "b")) == [("view", "b", 0.2)]
    # 0.1 s from the nearest state, and a later state is already past it: it can never pair
    assert kinds(p.add_image(int(10.5 * S), "c")) == [("stale", "c", None)]


def test_an_image_waits_for_its_state_and_a_late_state_goes_to_its_place() -> None:
    p = ViewPairing(tolerance=0.05)
    p.add_state(10 * S, 0.0)
    assert p.add_image(12 * S, "a") == []  # its state is on its way
    assert kinds(p.add_state(12 * S, 0.3)) == [("view", "a", 0.3)]
    p.add_state(14 * S, 0.5)
    p.add_state(13 * S, 0.4)  # late: kept in time order
    assert [t for t, _ in p.joints] == [10 * S, 12 * S, 13 * S, 14 * S]
    assert kinds(p.add_image(13 * S, "b")) == [("view", "b", 0.4)]


def test_the_waiting_queue_is_bounded_and_a_passed_image_is_skipped() -> None:
    """Images pushed out of the queue are dropped, oldest first (the receiver is behind);
    images a later state has passed are skipped (no state near them will come)."""
    p = ViewPairing(tolerance=0.05)
    p.add_state(1 * S, 0.0)
    out = [o for k in range(WAITING_IMAGES + 5) for o in p.add_image((2 + k) * S, k)]
    assert [o.kind for o in out] == ["dropped"] * 5 and [o.image for o in out] == list(range(5))
    assert len(p.waiting) == WAITING_IMAGES
    out = p.add_state(100 * S, 1.0)  # past every waiting image: none can pair any more
    assert [o.kind for o in out] == ["skipped"] * WAITING_IMAGES and not p.waiting


def test_a_view_is_fused_once_a_repeat_is_answered_again_an_older_one_is_stale() -> None:
    p = ViewPairing(tolerance=0.05)
    p.add_state(5 * S, 0.2)
    assert kinds(p.add_image(5 * S, "v")) == [("view", "v", 0.2)]
    assert kinds(p.add_image(5 * S, "again")) == [("repeat", "again", None)]
    assert kinds(p.add_image(5 * S - 1, "older")) == [("stale", "older", None)]
    assert p.reset() == [] and p.fused_ns == -1
    assert kinds(p.add_image(5 * S, "new object")) == [("view", "new object", 0.2)]


def test_reset_skips_the_images_still_waiting() -> None:
    p = ViewPairing(tolerance=0.05)
    p.add_image(3 * S, "a")
    p.add_image(4 * S, "b")
    assert kinds(p.reset()) == [("reset", "a", None), ("reset", "b", None)]
    assert not p.waiting


def test_a_streaming_camera_gives_a_view_once_the_wrist_is_still_at_a_new_angle() -> None:
    p = ViewPairing(tolerance=0.05, settle=0.5)
    for k in range(11):  # still at 0.0 for a second
        p.add_state(k * S // 10, 0.0)
    assert kinds(p.add_image(S, "first")) == [("view", "first", 0.0)]
    p.decided(0.5)  # the decision turns the wrist to 0.5
    for k in range(11, 16):  # moving
        p.add_state(k * S // 10, (k - 10) * 0.1)
    assert [o.kind for o in p.add_image(int(1.5 * S), "moving")] == ["moving"]
    for k in range(16, 23):  # still at 0.5 from 1.5 s
        p.add_state(k * S // 10, 0.5)
    assert [o.kind for o in p.add_image(int(1.9 * S), "too soon")] == ["moving"]
    assert kinds(p.add_image(int(2.2 * S), "settled")) == [("view", "settled", 0.5)]


def test_a_stream_stays_put_where_the_decision_asked_for_no_move() -> None:
    p = ViewPairing(tolerance=0.05, settle=0.2)
    for k in range(30):
        p.add_state(k * S // 10, 0.3)
    assert [o.kind for o in p.add_image(S, "a")] == ["view"]
    p.decided(0.3)  # a turn clipped at the joint's end: no move
    assert [o.kind for o in p.add_image(int(1.2 * S), "b")] == ["moving"]  # not settled since a
    assert [o.kind for o in p.add_image(int(1.3 * S), "c")] == ["view"]


def test_a_settle_longer_than_the_history_is_known() -> None:
    p = ViewPairing(tolerance=0.05, settle=60.0)
    for k in range(JOINT_HISTORY + 1):
        p.add_state(k * S // 100, 0.0)
    ns = JOINT_HISTORY * S // 100
    assert [o.kind for o in p.add_image(ns, "a")] == ["moving"]
    assert p.settle_outlasts_history(ns)
    assert not ViewPairing(0.05, settle=0.01).settle_outlasts_history(ns)


def test_a_stamp_at_zero_or_far_ahead_cannot_be_paired() -> None:
    now = 10**5 * S
    assert bad_stamp(0, now) == "no stamp (0)"
    assert bad_stamp(now + int((FUTURE_STAMP + 1) * S), now).startswith("a stamp 6 s ahead")
    assert bad_stamp(now + int((FUTURE_STAMP - 1) * S), now) is None
    assert bad_stamp(now - 3600 * S, now) is None
