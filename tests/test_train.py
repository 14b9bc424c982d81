"""Training (Algorithm 1): learning, schedules, gradient routing, determinism, resume."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from same_tensors import assert_same_tensors, same_tensors

from daor.common.errors import InputError
from daor.data.sim.toy import make_toy
from daor.data.store.tracks import write_store
from daor.env.rotation import RotationEnv
from daor.evaluation.accuracy import evaluate
from daor.evaluation.trained_run import TrainedRun
from daor.model import DAORNetwork
from daor.model.dirichlet import init_alpha
from daor.recognizer import ActiveRecognizer
from daor.run.checkpoint import load_checkpoint
from daor.run.config import TrainConfig
from daor.train import preset, train
from daor.train.algorithm import epsilon_greedy
from daor.train.alpha_choice import Candidate
from daor.train.metrics import read_metrics
from daor.train.schedules import epsilon_at, lr_at


def tiny(toy_path: Path, out: Path, **kw) -> object:
    """The quick preset (two-phase), sized for the toy store: 3 trunk steps per epoch."""
    base = dict(data=str(toy_path), out=str(out), trunk_epochs=3, trunk_batch=32,
                head_iterations=2, head_batch=16)
    base.update(kw)
    return preset("quick", **base)


def tiny_paper(toy_path: Path, out: Path, **kw) -> object:
    """The paper preset (Algorithm 1), sized for the toy store."""
    base = dict(data=str(toy_path), out=str(out), iterations=4, batch_size=4, checkpoint_every=2)
    base.update(kw)
    return preset("paper", **base)


def test_paper_preset_is_the_papers_protocol() -> None:
    c = preset("paper")
    assert (c.iterations, c.batch_size, c.horizon, c.lr) == (4000, 128, 5, 0.1)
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
    assert (c.head_iterations, c.head_members) == (0, 1)  # the paper's one head, no value phase
    assert c.recipe == "algorithm1" and (c.dropout, c.momentum, c.optimizer) == (0.5, 0.0, "sgd")
    assert TrainConfig.preset("paper") == c
    assert TrainConfig() == preset("quick") and TrainConfig().recipe == "two-phase"


def test_options_of_the_other_recipe_are_refused() -> None:
    with pytest.raises(InputError, match=r"iterations.*two-phase"):
        preset("quick", iterations=10).validate()
    with pytest.raises(InputError, match=r"trunk_epochs.*algorithm1"):
        preset("paper", trunk_epochs=2).validate()
    with pytest.raises(InputError, match=r"trunk_batch.*algorithm1"):  # however it is built
        TrainConfig(recipe="algorithm1", alpha_fit="online", trunk_batch=8).validate()
    preset("paper", iterations=10).validate()  # its own recipe's options are its to set
    with pytest.raises(InputError, match="alpha_fit online"):
        preset("quick", alpha_fit="online").validate()
    with pytest.raises(InputError, match="unknown `optimizer`"):
        preset("paper", optimizer="rmsprop").validate()
    with pytest.raises(InputError, match="`head_members` must be at least 1"):
        preset("quick", head_members=0).validate()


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
        tiny(toy_path, tmp_path / "r", trunk_epochs=8, trunk_batch=16, encoding="nb",
             validation_tracks=0, augment=False, head_iterations=20),
        tensorboard=False,
    )
    rows = read_metrics(run)
    cl = [float(r["losses/cl"]) for r in rows]
    assert np.mean(cl[-3:]) < np.mean(cl[:3]) - 0.2
    results, _ = evaluate(TrainedRun.load(run), ["daor"], no_revisit=False)
    assert results[0].accuracy[0] > 0.45  # chance is 0.25 with 4 objects


@pytest.mark.slow
def test_same_seed_same_model_and_metrics(toy_path: Path, tmp_path: Path) -> None:
    a = train(tiny(toy_path, tmp_path / "a"), tensorboard=False)
    b = train(tiny(toy_path, tmp_path / "b"), tensorboard=False)
    c = train(tiny(toy_path, tmp_path / "c", seed=1), tensorboard=False)
    wa, wb, wc = (load_file(str(r / "model.safetensors")) for r in (a, b, c))
    assert_same_tensors(wa, wb)
    assert wa.keys() == wc.keys() and not same_tensors(wa, wc)
    assert (a / "metrics.csv").read_text() == (b / "metrics.csv").read_text()


@pytest.mark.slow
def test_resume_equals_an_uninterrupted_run(toy_path: Path, tmp_path: Path) -> None:
    full = train(tiny_paper(toy_path, tmp_path / "full", encoding="dirichlet", no_revisit=True))

    def stop_after_3(phase: str, done: int, total: int, metrics: dict) -> None:
        if done == 3:  # one iteration past the checkpoint at 2: that work is lost
            raise KeyboardInterrupt

    config = tiny_paper(toy_path, tmp_path / "cut", encoding="dirichlet", no_revisit=True)
    with pytest.raises(KeyboardInterrupt):
        train(config, progress=stop_after_3)
    ckpt = load_checkpoint(tmp_path / "cut")
    assert (ckpt["phase"], ckpt["state"]["iteration"]) == ("algorithm1", 2)
    assert not (tmp_path / "cut" / "model.safetensors").exists()
    resumed = train(config, resume=True)
    w_full, w_res = (load_file(str(r / "model.safetensors")) for r in (full, resumed))
    assert_same_tensors(w_full, w_res)
    assert (full / "metrics.csv").read_text() == (resumed / "metrics.csv").read_text()


@pytest.mark.slow
def test_checkpoint_round_trip(toy_path: Path, tmp_path: Path) -> None:
    """Between phases the checkpoint holds the results so far and the network; a finished
    run drops it (only a resume reads it), and resuming a finished run changes nothing."""
    def stop_in_values(phase: str, done: int, total: int, metrics: dict) -> None:
        if phase == "values":
            raise KeyboardInterrupt

    config = tiny(toy_path, tmp_path / "r")
    with pytest.raises(KeyboardInterrupt):
        train(config, progress=stop_in_values, tensorboard=False)
    ckpt = load_checkpoint(tmp_path / "r")
    assert ckpt["format"] == "daor-checkpoint" and ckpt["phase"] is None  # between phases
    assert ckpt["results"]["trunk"]["epochs"] == 3 and list(ckpt["results"]) == ["trunk"]
    run = train(config, resume=True, tensorboard=False)
    assert not (run / "checkpoint.pt").exists()
    net = TrainedRun.load(run).net
    trunk = {k: v for k, v in ckpt["model"].items() if k.startswith("trunk.")}
    assert_same_tensors({k: v for k, v in net.state_dict().items() if k in trunk}, trunk)
    whole = train(tiny(toy_path, tmp_path / "whole"), tensorboard=False)
    assert_same_tensors(TrainedRun.load(whole).net.state_dict(), net.state_dict())
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    assert train(config, resume=True, tensorboard=False) == run  # finished: nothing to do
    assert {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()} == before
    saved = json.loads((run / "config.json").read_text())
    assert saved["trunk_epochs"] == 3 and saved["encoding"] == "dirichlet"


@pytest.mark.slow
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
    """One move on cached trunk outputs gives Algorithm 1's episodes, targets and head
    gradients."""
    from daor.train.algorithm import train_iteration
    from daor.train.heads import head_iteration
    from daor.train.random_state import RandomState

    env = RotationEnv(toy_path, "train", "left", no_revisit=True)
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, env.num_actions, "dirichlet", 64, dropout=0.0)
    with torch.no_grad():
        net.fusion.log_alpha.add_(0.3 * torch.randn_like(net.fusion.log_alpha))
        net.temperature.fill_(1.7)
    log_b, _, feat = net.perceive_frames(env.observations)
    config = preset("paper", horizon=1, batch_size=16, augment=False, grad_clip=0.0)
    params = net.action_parameters()
    results = []
    for cached in (False, True):
        rng = RandomState.from_seed(5, seed_global=False)
        sgd = torch.optim.SGD(net.parameters(), lr=0.0)  # gradients only: weights stay
        if cached:
            m = head_iteration(net, env, log_b, feat, sgd, 16, 1, config.gamma, 0.5, [rng])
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
    assert g_full[0].abs().sum() > 0


def test_validation_tracks_are_whole_held_out_training_tracks(toy_path: Path) -> None:
    from daor.data.store.tracks import open_store
    from daor.data.store.validation import validation_tracks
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



def test_validation_tracks_are_held_out_only_where_their_frames_could_fit_alpha(
        toy_path: Path) -> None:
    """`where_alpha_fits`: the toy store's 96 validation frames fit the 4·10·4 = 160 α
    parameters at one frame per 5 (or fewer) parameters, not at one per 1; `always` holds
    them out regardless; a run of an older daor (no `validation_rule` in config.json) held
    them out always."""
    from daor.data.store.tracks import open_store
    from daor.data.store.validation import validation_tracks

    a = open_store(toy_path).arrays
    held = validation_tracks(a, "left", 1, seed=0)
    frames = int(np.isin(a.frame_track, held).sum())
    assert frames == 96
    for per_frame, kept in ((5.0, True), (160 / 96, True), (1.6, False), (1.0, False)):
        config = TrainConfig(arm="left", alpha_parameters_per_belief=per_frame)
        split, note = config.validation_split(a)
        assert np.array_equal(split, held if kept else held[:0]), per_frame
        assert (note == "") == kept
        if not kept:
            assert note == (f"none held out: their 96 frames could fit no α (160 parameters, "
                            f"a frame for every {per_frame:g} needed); the trunk trains on them")
        always = TrainConfig(arm="left", alpha_parameters_per_belief=per_frame,
                             validation_rule="always")
        assert np.array_equal(always.validation_split(a)[0], held)
    assert TrainConfig.from_dict({"arm": "left"}).validation_rule == "always"
    # an older run that held out none reads as today's default: the rule changes nothing there
    assert TrainConfig.from_dict({"validation_tracks": 0}).validation_rule == "where_alpha_fits"
    assert TrainConfig().validation_rule == "where_alpha_fits"


@pytest.mark.slow
def test_a_run_whose_validation_tracks_could_fit_no_alpha_trains_on_them(
        toy_path: Path, tmp_path: Path) -> None:
    """Given back by `validation_rule`, the validation tracks are trained on exactly as if
    none had been asked for (the same weights, bit for bit), and the run says why."""
    given_back = train(tiny(toy_path, tmp_path / "back", alpha_parameters_per_belief=1.0),
                       tensorboard=False)
    none = train(tiny(toy_path, tmp_path / "none", alpha_parameters_per_belief=1.0,
                      validation_tracks=0), tensorboard=False)
    assert_same_tensors(load_file(str(given_back / "model.safetensors")),
                        load_file(str(none / "model.safetensors")))
    summary = json.loads((given_back / "summary.json").read_text())
    assert summary["validation_tracks"] == []
    assert summary["fitted"]["validation tracks"].startswith("none held out: their 96 frames")
    assert "validation tracks" not in json.loads((none / "summary.json").read_text())["fitted"]
    saved = json.loads((given_back / "config.json").read_text())
    assert saved["validation_rule"] == "where_alpha_fits" and saved["validation_tracks"] == 1

@pytest.mark.slow
def test_finished_run_reports_what_each_phase_did(toy_path: Path, tmp_path: Path) -> None:
    run = train(tiny(toy_path, tmp_path / "r", head_iterations=3, head_batch=64), tensorboard=False)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["recipe"] == "two-phase" and len(summary["validation_tracks"]) == 4
    assert summary["trunk"]["epochs"] == 3 and 1 <= summary["trunk"]["selected_epoch"] <= 3
    cal = summary["calibration"]
    assert 0.05 <= cal["temperature"] <= 20 and 0 <= cal["ece"] <= 1
    assert summary["alpha_fit"]["nll"] <= summary["alpha_fit"]["nll_before"]
    assert summary["head"]["episodes"] == 5 * 3 * 64 and summary["head"]["members"] == 5
    assert set(summary["fitted"]) == {"temperature", "alpha", "action heads"}
    assert set(summary["seconds"]) == {"trunk", "folds", "values", "joint", "total"}
    assert summary["seconds"]["folds"] == 0.0 and "out_of_fold" not in summary  # no folds
    assert summary["seconds"]["joint"] == 0.0 and "joint" not in summary  # no joint phase
    net = TrainedRun.load(run).net
    assert float(net.temperature) == pytest.approx(cal["temperature"])
    rows = read_metrics(run)
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    best = min(rows, key=lambda r: float(r["trunk/val_nll"]))
    assert int(best["iteration"]) == summary["trunk"]["selected_epoch"]


@pytest.mark.slow
def test_a_run_without_validation_tracks_says_what_it_skipped(toy_path: Path, tmp_path: Path,
                                                              caplog) -> None:
    with caplog.at_level("WARNING", logger="daor"):
        run = train(tiny(toy_path, tmp_path / "r", validation_tracks=0), tensorboard=False)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["fitted"]["temperature"].startswith("not fitted: no validation tracks")
    assert summary["fitted"]["alpha"].startswith("not fitted: no validation tracks")
    assert summary["trunk"]["selected_epoch"] == 3  # the last: nothing to select by
    assert "last epoch" in summary["trunk"]["selected_by"]
    messages = [r.getMessage() for r in caplog.records]
    assert sum("temperature not fitted" in m for m in messages) == 1
    assert sum("alpha not fitted" in m for m in messages) == 1


@pytest.mark.slow
def test_alpha_with_too_few_held_out_beliefs_stays_naive_bayes(tmp_path: Path, caplog) -> None:
    """Twelve objects, one 8-frame validation track each: 96 beliefs for 12·H·12 α parameters,
    more than ten per belief. Asked for the full α, the run keeps the Naive Bayes point and
    says why; left to choose, it scores the Naive Bayes point and the shared α only, and
    records why the full α was not a candidate. (The validation tracks are held out
    `always` here: by default such a run gives them back to the trunk, the test below.)"""
    store = write_store(tmp_path / "many.h5", make_toy(seed=2, num_objects=12, frames_per_track=8))
    with caplog.at_level("WARNING", logger="daor"):
        run = train(tiny(store, tmp_path / "r", validation_tracks=1, alpha_form="full",
                         validation_rule="always"), tensorboard=False)
    summary = json.loads((run / "summary.json").read_text())
    net = TrainedRun.load(run).net
    beliefs, parameters = 12 * 8, net.fusion.log_alpha.numel()
    per_belief = TrainConfig().alpha_parameters_per_belief
    assert parameters > per_belief * beliefs
    refused = (f"the full α refused: {beliefs:,} held-out beliefs for {parameters:,} "
               f"parameters, fewer than one per {per_belief:g}")
    assert summary["fitted"]["alpha"] == f"not fitted: {refused} (set to the Naive Bayes point)"
    assert summary["fitted"]["temperature"] == "validation tracks"  # one number: still fitted
    assert "alpha_fit" not in summary
    naive = init_alpha(net.num_classes, net.num_actions)
    assert torch.allclose(net.fusion.log_alpha.exp(), naive, rtol=1e-6)
    assert sum("alpha not fitted" in r.getMessage() for r in caplog.records) == 1

    chose = train(tiny(store, tmp_path / "auto", validation_tracks=1, alpha_form="auto",
                       validation_rule="always"), tensorboard=False)
    fit = json.loads((chose / "summary.json").read_text())["alpha_fit"]
    assert fit["refused"] == refused
    assert set(fit["held_out_nll"]) == {"naive_bayes", "shared (λ 0.3)", "shared (λ 3)"}
    assert fit["held_out_nll"][Candidate(fit["form"], fit["penalty"]).name] == min(
        fit["held_out_nll"].values())


@pytest.mark.slow
def test_a_dirichlet_runs_alpha_moves_where_its_held_out_beliefs_can_fit_it(
        toy_path: Path, tmp_path: Path) -> None:
    """On the toy store (96 held-out beliefs for 160 parameters) both forms are fitted: α
    leaves the Naive Bayes point, the shared α the same in every column, and the options are
    in config.json."""
    for form in ("full", "shared"):
        run = train(tiny(toy_path, tmp_path / form, alpha_form=form), tensorboard=False)
        summary = json.loads((run / "summary.json").read_text())
        assert summary["alpha_fit"]["form"] == form and "refused" not in summary["alpha_fit"]
        said = summary["fitted"]["alpha"]  # the paper's form unnamed; a shared one with its λ
        assert said == "validation tracks" if form == "full" else said.startswith(
            "validation tracks: shared (λ ")
        log_alpha = TrainedRun.load(run).net.fusion.log_alpha.detach()
        naive = init_alpha(log_alpha.shape[0], log_alpha.shape[1]).log()
        assert (log_alpha - naive).abs().max() > 0.01
        same_columns = torch.equal(log_alpha[:, :1].expand_as(log_alpha), log_alpha)
        assert same_columns == (form == "shared")
        saved = json.loads((run / "config.json").read_text())
        assert saved["alpha_form"] == form and saved["alpha_penalties"] == [0.3, 3.0]


def test_a_trunk_at_chance_is_said(caplog) -> None:
    """Under twice chance on its own training frames, one warning line; above, none."""
    from daor.train.value_phase import check_trunk_learned

    over = TrainConfig().learned_over_chance
    with caplog.at_level("WARNING", logger="daor"):
        assert not check_trunk_learned(0.9 * over / 136, 136, over)
        assert check_trunk_learned(1.1 * over / 136, 136, over)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "has learned next to nothing" in lines[0]
    assert "(chance 0.7%)" in lines[0]


def test_epsilon_falls_in_the_stages_the_config_gives() -> None:
    c = TrainConfig(recipe="algorithm1", iterations=6, epsilon_start=0.9, epsilon_end=0.1,
                    epsilon_stages=3, alpha_fit="online")
    assert [epsilon_at(c, i) for i in range(6)] == pytest.approx([0.9, 0.9, 0.5, 0.5, 0.1, 0.1])
    one = TrainConfig(recipe="algorithm1", epsilon_stages=1, alpha_fit="online")
    assert {epsilon_at(one, i) for i in (0, 2000, 3999)} == {one.epsilon_end}


def test_alpha_fit_steps_set_how_far_alpha_moves_from_naive_bayes(toy_path: Path) -> None:
    """No steps leave α at the Naive Bayes point; some steps lower the NLL (eq. 9) from
    there, one reported step at a time."""
    from daor.train.alpha_choice import fit_full, generative_nll, sample_episodes

    env = RotationEnv(str(toy_path), "train", "left")
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, env.num_actions, "dirichlet", 64)
    with torch.no_grad():
        log_b = net.perceive_frames(env.observations)[0]
    net.fusion.reset_to_naive_bayes()
    naive_bayes = net.fusion.log_alpha.detach().clone()
    ep = sample_episodes(env, log_b, 5, 64, torch.Generator().manual_seed(0))
    every = ep.weights(None)
    with torch.no_grad():
        before = float(generative_nll(net.fusion, ep, every))
    fit_full(net.fusion, ep, every, steps=0, lr=0.05)
    assert torch.equal(net.fusion.log_alpha, naive_bayes)
    steps: list[int] = []
    fit_full(net.fusion, ep, every, steps=20, lr=0.05, on_step=steps.append)
    assert steps == list(range(1, 21))
    with torch.no_grad():
        assert float(generative_nll(net.fusion, ep, every)) < before


def test_shaping_telescopes_to_minus_the_first_potential() -> None:
    """Over any episode the discounted shaping terms sum to −Φ(s_0), whatever the actions
    did: the shaped return differs from eq. 11's by a constant of the start, so the best
    policy is the same. Potentials are floored."""
    from daor.train.q_learning import POTENTIAL_FLOOR, shaping

    gamma, scale, moves = 0.9, 0.5, 5
    g = torch.Generator().manual_seed(0)
    log_p = -torch.rand(7, moves + 1, generator=g) * 15  # log P(true | s_t), some below −10
    total = sum(gamma**t * shaping(log_p[:, t], log_p[:, t + 1], gamma, t == moves - 1, scale)
                for t in range(moves))
    torch.testing.assert_close(total, -scale * log_p[:, 0].clamp(min=POTENTIAL_FLOOR))
    assert float(shaping(torch.tensor(-50.0), torch.tensor(-50.0), 1.0, False, 1.0)) == 0.0


@pytest.mark.slow
def test_train_leaves_the_callers_threads_and_generators_as_they_were(
        toy_path: Path, tmp_path: Path) -> None:
    """A library call changes no process-wide state: the run's threads and its seeding of
    the global generator (for dropout) are undone when it returns, and the run is the same
    whatever the caller's generator held."""
    threads = torch.get_num_threads()
    torch.manual_seed(123)
    state = torch.get_rng_state()
    run = train(tiny(toy_path, tmp_path / "a", threads=1), tensorboard=False)
    assert torch.get_num_threads() == threads
    assert torch.equal(torch.get_rng_state(), state)
    torch.manual_seed(456)
    again = train(tiny(toy_path, tmp_path / "b", threads=1), tensorboard=False)
    assert_same_tensors(load_file(str(run / "model.safetensors")),
                        load_file(str(again / "model.safetensors")))
