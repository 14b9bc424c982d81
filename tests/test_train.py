"""Training (Algorithm 1): learning, schedules, gradient routing, determinism, resume."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from daor.errors import InputError
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.model import DAORNetwork
from daor.recognizer import ActiveRecognizer
from daor.train import preset, train
from daor.train.algorithm import epsilon_greedy, lr_at
from daor.train.checkpoint import load_checkpoint
from daor.train.config import epsilon_at
from daor.train.metrics import read_metrics


def tiny(toy_path: Path, out: Path, **kw) -> object:
    base = dict(data=str(toy_path), out=str(out), iterations=4, batch_size=4, checkpoint_every=2)
    base.update(kw)
    return preset("quick", **base)


def test_paper_preset_is_the_papers_protocol() -> None:
    c = preset("paper")
    assert (c.iterations, c.batch_size, c.moves, c.lr) == (4000, 128, 5, 0.1)
    assert c.lr_milestones == (400, 800, 1200, 1500) and c.lr_decay == 0.5
    assert [lr_at(c, i) for i in (0, 399, 400, 800, 1200, 1500, 3999)] == [
        0.1,
        0.1,
        0.05,
        0.025,
        0.0125,
        0.00625,
        0.00625,
    ]
    eps = [epsilon_at(c, i) for i in range(c.iterations)]
    assert eps[0] == pytest.approx(0.9) and eps[-1] == pytest.approx(0.1)
    assert all(a >= b for a, b in itertools.pairwise(eps))  # step-wise, falling
    assert len({round(e, 6) for e in eps}) == 9
    assert (c.head_iterations, c.head_members) == (0, 1)  # the paper's one head, no head phase


def test_epsilon_greedy_respects_the_mask() -> None:
    g = torch.Generator().manual_seed(0)
    q = torch.arange(10.0).repeat(1000, 1)
    allowed = torch.zeros(1000, 10, dtype=torch.bool)
    allowed[:, [1, 4]] = True
    greedy = epsilon_greedy(q, allowed, 0.0, g)
    assert (greedy == 4).all()
    mixed = epsilon_greedy(q, allowed, 1.0, g)
    assert set(mixed.tolist()) == {1, 4}
    assert 400 < int((mixed == 1).sum()) < 600


def test_gradients_are_routed_as_the_paper_says() -> None:
    torch.manual_seed(0)
    net = DAORNetwork(4, 3, "dirichlet", image_size=64)
    obs = torch.randint(0, 255, (2, 64, 64, 3), dtype=torch.uint8)
    out = net.step(obs, net.initial_state(2), None)
    # C_CL reaches the visual layers, never the action layers or α.
    torch.nn.functional.cross_entropy(out.logits, torch.tensor([0, 1])).backward(retain_graph=True)
    assert all(p.grad is None for p in net.action_parameters() + net.belief_parameters())
    assert all(p.grad is not None for p in net.visual_parameters())
    net.zero_grad(set_to_none=True)
    # C_RL reaches the action layers and the visual layers, not α.
    out.q.sum().backward(retain_graph=True)
    assert all(p.grad is not None for p in net.action_parameters())
    assert net.trunk.conv[0][0].weight.grad is not None
    assert net.fusion.log_alpha.grad is None
    net.zero_grad(set_to_none=True)
    # The Dirichlet likelihood reaches α only.
    net.fusion.negative_log_likelihood(out.log_belief, torch.tensor([0, 1]), None).backward()
    assert net.fusion.log_alpha.grad is not None
    assert all(p.grad is None for p in net.visual_parameters() + net.action_parameters())


@pytest.mark.slow
def test_short_run_lowers_the_loss_and_beats_chance(toy_path: Path, tmp_path: Path) -> None:
    run = train(
        tiny(
            toy_path,
            tmp_path / "r",
            iterations=24,
            batch_size=16,
            encoding="nb",
            checkpoint_every=24,
            validation_tracks=0,  # Algorithm 1 on all training tracks, as the paper
            augment=False,
        ),
        tensorboard=False,
    )
    rows = read_metrics(run)
    cl = [float(r["losses/cl"]) for r in rows]
    assert np.mean(cl[-4:]) < np.mean(cl[:4]) - 0.2
    results, _ = evaluate(TrainedRun.load(run), ["daor"], no_revisit=False)
    assert results[0].accuracy[0] > 0.45  # chance is 0.25 with 4 objects


def test_same_seed_same_model_and_metrics(toy_path: Path, tmp_path: Path) -> None:
    a = train(tiny(toy_path, tmp_path / "a"), tensorboard=False)
    b = train(tiny(toy_path, tmp_path / "b"), tensorboard=False)
    c = train(tiny(toy_path, tmp_path / "c", seed=1), tensorboard=False)
    wa, wb, wc = (load_file(str(r / "model.safetensors")) for r in (a, b, c))
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert not all(torch.equal(wa[k], wc[k]) for k in wa)
    assert (a / "metrics.csv").read_text() == (b / "metrics.csv").read_text()


def test_resume_equals_an_uninterrupted_run(toy_path: Path, tmp_path: Path) -> None:
    full = train(tiny(toy_path, tmp_path / "full", encoding="dirichlet", no_revisit=True))

    def stop_after_3(done: int, total: int, metrics: dict) -> None:
        if done == 3:  # one iteration past the checkpoint at 2: that work is lost
            raise KeyboardInterrupt

    config = tiny(toy_path, tmp_path / "cut", encoding="dirichlet", no_revisit=True)
    with pytest.raises(KeyboardInterrupt):
        train(config, progress=stop_after_3)
    assert load_checkpoint(tmp_path / "cut")["iteration"] == 2
    assert not (tmp_path / "cut" / "model.safetensors").exists()
    resumed = train(config, resume=True)
    w_full, w_res = (load_file(str(r / "model.safetensors")) for r in (full, resumed))
    assert all(torch.equal(w_full[k], w_res[k]) for k in w_full)
    assert (full / "metrics.csv").read_text() == (resumed / "metrics.csv").read_text()


def test_checkpoint_round_trip(toy_path: Path, tmp_path: Path) -> None:
    run = train(tiny(toy_path, tmp_path / "r"), tensorboard=False)
    ckpt = load_checkpoint(run)
    assert ckpt["iteration"] == 4 and ckpt["format"] == "daor-checkpoint"
    net = TrainedRun.load(run).net
    for k, v in net.state_dict().items():
        assert torch.equal(v, ckpt["model"][k])
    config = json.loads((run / "config.json").read_text())
    assert config["iterations"] == 4 and config["encoding"] == "dirichlet"


def test_recognizer_api_for_a_robot(toy_store, toy_path: Path, tmp_path: Path) -> None:
    run = train(tiny(toy_path, tmp_path / "r", no_revisit=True), tensorboard=False)
    rec = ActiveRecognizer.load(run)
    images = toy_store.images(np.arange(3))
    angles = toy_store.arrays.frame_angle[:3]
    first = rec.observe(images[0], angle=float(angles[0]))
    assert first.belief.shape == (4,) and first.belief.sum() == pytest.approx(1.0, abs=1e-5)
    assert 0 <= first.action < 10 and first.rotation == pytest.approx(
        [
            -np.pi / 4,
            -np.pi / 8,
            -np.pi / 16,
            -np.pi / 32,
            -np.pi / 64,
            np.pi / 64,
            np.pi / 32,
            np.pi / 16,
            np.pi / 8,
            np.pi / 4,
        ][first.action]
    )
    second = rec.observe(images[1], angle=float(angles[1]))
    rec.reset()
    again = rec.observe(images[0], angle=float(angles[0]))
    np.testing.assert_allclose(again.belief, first.belief, rtol=1e-5)
    assert second.label_name in toy_store.class_names


def test_cached_head_step_equals_the_full_step(toy_path: Path) -> None:
    """One move on cached trunk outputs gives Algorithm 1's targets and head and α gradients."""
    from daor.env.rotation import RotationEnv
    from daor.train.algorithm import train_iteration
    from daor.train.cached_q import head_iteration
    from daor.train.random_state import RandomState

    env = RotationEnv(toy_path, "train", "left", no_revisit=True)
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, env.num_actions, "dirichlet", 64, dropout=0.0)
    with torch.no_grad():
        net.fusion.log_alpha.add_(0.3 * torch.randn_like(net.fusion.log_alpha))
        net.temperature.fill_(1.7)
    log_b, _, feat = net.perceive_frames(env.observations)
    config = preset("quick", moves=1, batch_size=16, augment=False, grad_clip=0.0)
    params = net.action_parameters() + net.belief_parameters()
    results = []
    for cached in (False, True):
        rng = RandomState.from_seed(5, seed_global=False)
        sgd = torch.optim.SGD(net.parameters(), lr=0.0)  # gradients only: weights stay
        if cached:
            m = head_iteration(net, env, log_b, feat, sgd, 16, 1, config.gamma, 0.5, rng,
                               train_alpha=True)
            metrics = (m["head/rl"], m["head/reward"])
        else:
            m = train_iteration(net, env, sgd, config, 0.5, rng)
            metrics = (m["losses/rl"], m["train/reward"])
        results.append((metrics, [p.grad.clone() for p in params], env.visited.clone()))
    (full, g_full, seen_full), (cached, g_cached, seen_cached) = results
    assert torch.equal(seen_full, seen_cached)  # the same episodes and actions
    assert cached == pytest.approx(full, rel=1e-5)  # the same C_RL (so targets) and rewards
    for a, b in zip(g_full, g_cached, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    assert g_full[-1].abs().sum() > 0  # α did get a gradient


def test_double_dqn_target_values_the_online_choice_with_the_target_network() -> None:
    from daor.train.q_learning import td_target

    reward = torch.tensor([1.0, -1.0])
    next_q = torch.tensor([[1.0, 5.0, 3.0], [2.0, 4.0, 8.0]])  # the target network's values
    online = torch.tensor([[9.0, 0.0, 2.0], [0.0, 7.0, 1.0]])
    allowed = torch.tensor([[False, True, True], [True, True, True]])
    # plain: max over the allowed target values; double: the target's value of the online
    # network's best allowed action (row 0: index 2, as index 0 is not allowed; row 1: 1)
    plain = td_target(reward, next_q, allowed, 0.5, last=False)
    double = td_target(reward, next_q, allowed, 0.5, last=False, select_q=online)
    assert plain.tolist() == [1.0 + 0.5 * 5.0, -1.0 + 0.5 * 8.0]
    assert double.tolist() == [1.0 + 0.5 * 3.0, -1.0 + 0.5 * 4.0]
    assert td_target(reward, next_q, allowed, 0.5, True, online).tolist() == [1.0, -1.0]


def test_head_target_network_bootstraps_from_its_own_copy(toy_path: Path) -> None:
    """A target head equal to the head gives the plain step; a zero one leaves rewards alone."""
    import copy

    from daor.env.rotation import RotationEnv
    from daor.train.cached_q import head_iteration
    from daor.train.random_state import RandomState

    env = RotationEnv(toy_path, "train", "left", no_revisit=True)
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, env.num_actions, "dirichlet", 64, dropout=0.0)
    log_b, _, feat = net.perceive_frames(env.observations)
    zero = copy.deepcopy(net.head)
    for p in zero.parameters():
        torch.nn.init.zeros_(p)

    def losses(target: torch.nn.Module | None, double: bool = False) -> dict[str, float]:
        sgd = torch.optim.SGD(net.parameters(), lr=0.0)
        return head_iteration(net, env, log_b, feat, sgd, 16, 2, 0.9, 0.5,
                              RandomState.from_seed(5, seed_global=False), False, target, double)

    plain = losses(None)
    assert losses(copy.deepcopy(net.head)) == plain  # a fresh copy changes nothing
    assert losses(copy.deepcopy(net.head), double=True) == plain
    zeroed = losses(zero)  # targets R + 0.9 * 0: only the bootstrap changed
    assert zeroed["head/reward"] == plain["head/reward"]
    assert zeroed["head/rl"] != plain["head/rl"]


def test_trunk_rl_off_gives_the_trunk_the_classification_gradient_alone(toy_path: Path) -> None:
    """quick keeps C_RL off the trunk: its gradient is C_CL's alone; the head's is unchanged."""
    from daor.env.rotation import RotationEnv
    from daor.train.algorithm import train_iteration
    from daor.train.random_state import RandomState

    env = RotationEnv(toy_path, "train", "left")
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, env.num_actions, "nb", 64, dropout=0.0)
    grads = {}
    for trunk_rl in (True, False):
        config = preset("quick", encoding="nb", moves=1, batch_size=8, augment=False,
                        grad_clip=0.0, trunk_rl=trunk_rl, cl_frames="visited")
        rng = RandomState.from_seed(3, seed_global=False)
        sgd = torch.optim.SGD(net.parameters(), lr=0.0)  # gradients only: weights stay
        train_iteration(net, env, sgd, config, 0.5, rng)
        grads[trunk_rl] = [p.grad.clone() for p in net.parameters()]
    # the classification cost alone, on the same first views
    env.reset(8, generator=RandomState.from_seed(3, seed_global=False).episodes)
    net.train()
    net.zero_grad(set_to_none=True)
    _, logits, _ = net.perceive(env.observe())
    torch.nn.functional.cross_entropy(logits, env.labels()).backward()
    n_visual = len(net.visual_parameters())
    cl_grads = [p.grad for p in net.visual_parameters()]
    for off, cl in zip(grads[False][:n_visual], cl_grads, strict=True):
        torch.testing.assert_close(off, cl, rtol=1e-5, atol=1e-7)
    assert any(not torch.allclose(f, c)
               for f, c in zip(grads[True][:n_visual], cl_grads, strict=True))
    head = slice(n_visual, n_visual + len(net.action_parameters()))
    for a, b in zip(grads[False][head], grads[True][head], strict=True):
        torch.testing.assert_close(a, b)


def test_drawn_cl_frames_train_the_trunk_on_fresh_frames_only(toy_path: Path) -> None:
    """cl_frames=drawn: the trunk's gradient is C_CL on the frames drawn after the episodes'
    starts, none of it from the visited frames; the head's gradient is that of `visited`."""
    from daor.env.rotation import RotationEnv
    from daor.train.algorithm import train_iteration
    from daor.train.random_state import RandomState

    env = RotationEnv(toy_path, "train", "left")
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, env.num_actions, "nb", 64, dropout=0.0)
    grads = {}
    for cl_frames in ("visited", "drawn"):
        config = preset("quick", encoding="nb", moves=1, batch_size=8, augment=False,
                        grad_clip=0.0, cl_frames=cl_frames)
        sgd = torch.optim.SGD(net.parameters(), lr=0.0)
        train_iteration(net, env, sgd, config, 0.5, RandomState.from_seed(3, seed_global=False))
        grads[cl_frames] = [p.grad.clone() for p in net.parameters()]
    episodes = RandomState.from_seed(3, seed_global=False).episodes
    env.reset(8, generator=episodes)
    visited = env.observe()
    pick = torch.randint(env.num_frames, (8,), generator=episodes)
    assert not torch.equal(env.observations[pick], visited)
    net.train()
    net.zero_grad(set_to_none=True)
    _, logits, _ = net.perceive(env.observations[pick])
    torch.nn.functional.cross_entropy(logits, env.frame_label[pick]).backward()
    n_visual = len(net.visual_parameters())
    for got, want in zip(grads["drawn"][:n_visual], net.visual_parameters(), strict=True):
        torch.testing.assert_close(got, want.grad, rtol=1e-5, atol=1e-7)
    head = slice(n_visual, n_visual + len(net.action_parameters()))
    for a, b in zip(grads["drawn"][head], grads["visited"][head], strict=True):
        torch.testing.assert_close(a, b)
    with pytest.raises(InputError, match="trunk_rl"):
        preset("quick", trunk_rl=True, cl_frames="drawn").validate()


def test_validation_tracks_are_whole_held_out_training_tracks(toy_path: Path) -> None:
    from daor.data.store import open_store
    from daor.data.validation import validation_tracks
    from daor.env.rotation import RotationEnv

    a = open_store(toy_path).arrays
    held = validation_tracks(a, "left", 1, seed=0)
    num_classes = len(a.class_names)
    assert len(held) == num_classes  # one track per object
    assert set(a.track_label[held].tolist()) == set(range(num_classes))
    assert (a.track_split[held] == "train").all() and (a.track_arm[held] == "left").all()
    assert not np.array_equal(held, validation_tracks(a, "left", 1, seed=1))
    train_env = RotationEnv(toy_path, "train", "left", exclude_tracks=held)
    val_env = RotationEnv(toy_path, "train", "left", only_tracks=held)
    train_tracks = set(train_env.frame_track.tolist())
    assert train_tracks.isdisjoint(val_env.frame_track.tolist())  # no frame of a held-out track
    assert set(val_env.frame_track.tolist()) == set(held.tolist())
    assert train_env.num_frames + val_env.num_frames == RotationEnv(toy_path).num_frames
    assert len(validation_tracks(a, "left", 0, seed=0)) == 0
    assert len(validation_tracks(a, "left", 5, seed=0)) == num_classes  # keeps one to train


def test_finished_run_reports_calibration_and_head_phase(toy_path: Path, tmp_path: Path) -> None:
    run = train(tiny(toy_path, tmp_path / "r", head_iterations=3, head_batch=64), tensorboard=False)
    summary = json.loads((run / "summary.json").read_text())
    assert len(summary["validation_tracks"]) == 4
    cal = summary["calibration"]
    assert 0.05 <= cal["temperature"] <= 20 and 0 <= cal["ece"] <= 1
    assert summary["alpha_fit"]["nll"] <= summary["alpha_fit"]["nll_before"]
    assert summary["head"]["episodes"] == 5 * 3 * 64 and len(summary["head"]["members"]) == 5
    net = TrainedRun.load(run).net
    assert float(net.temperature) == pytest.approx(cal["temperature"])


def test_head_init_changes_only_the_head(toy_path: Path, tmp_path: Path) -> None:
    """`head_init` picks the head the head phase starts from; the trunk and α are the same."""
    nets = {
        init: TrainedRun.load(train(tiny(toy_path, tmp_path / init, head_iterations=2,
                                         head_batch=16, head_init=init, head_members=1),
                                    tensorboard=False)).net
        for init in ("fresh", "algorithm1")
    }
    fresh, kept = (dict(nets[k].named_parameters()) for k in ("fresh", "algorithm1"))
    for name, p in fresh.items():
        same = torch.equal(p, kept[name])
        assert same != name.startswith("head."), name


def test_head_members_are_trained_apart_and_averaged(toy_path: Path, tmp_path: Path) -> None:
    """Each member of an ensemble head gets its own head phase from its own fresh weights;
    the saved run loads back as the same ensemble, valuing actions by the members' mean."""
    from daor.model.action_head import ActionEnsemble

    config = tiny(toy_path, tmp_path / "r", head_iterations=2, head_batch=16,
                  head_init="fresh", head_members=3)
    run = train(config, tensorboard=False)
    summary = json.loads((run / "summary.json").read_text())
    assert len(summary["head"]["members"]) == 3 and summary["head"]["episodes"] == 3 * 2 * 16
    net = TrainedRun.load(run).net
    assert isinstance(net.head, ActionEnsemble) and len(net.head.members) == 3
    first, second = net.head.members[0], net.head.members[1]
    assert not torch.equal(first.lu.weight, second.lu.weight)
    state, features = torch.rand(4, first.relu3.in_features - 256), torch.rand(4, 256)
    mean = torch.stack([m(state, features) for m in net.head.members]).mean(0)
    assert torch.allclose(net.head(state, features), mean)
    # Algorithm 1 trains the paper's one head whatever head_members is: the same trunk and α
    one = TrainedRun.load(train(tiny(toy_path, tmp_path / "one", head_iterations=2,
                                     head_batch=16, head_init="fresh", head_members=1),
                                tensorboard=False)).net
    kept = dict(one.named_parameters())
    assert all(torch.equal(p, kept[n]) for n, p in net.named_parameters() if n in kept
               and not n.startswith("head."))
    # a finished run resumed loads its ensemble back and changes nothing
    before = load_file(str(run / "model.safetensors"))
    after = load_file(str(train(config, resume=True, tensorboard=False) / "model.safetensors"))
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before)
