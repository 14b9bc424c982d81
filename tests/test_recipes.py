"""The two recipes: the paper's Algorithm 1 against a stored reference, and the two-phase
recipe's trunk selection, batched head ensemble and resume in either phase."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from reference_weights import QUICK, REFERENCE, train_quick
from reference_weights import check as check_reference
from safetensors.torch import load_file
from same_tensors import assert_same_tensors, same_tensors

from daor.common.errors import InputError
from daor.data.sim.toy import make_toy
from daor.data.store.tracks import write_store
from daor.env.rotation import RotationEnv
from daor.model import DAORNetwork
from daor.model.action_head import ActionEnsemble
from daor.run.checkpoint import load_checkpoint
from daor.train import preset, train
from daor.train.heads import train_heads
from daor.train.metrics import read_metrics
from daor.train.random_state import RandomState


def quick(toy_path: Path, out: Path, **kw) -> object:
    base = dict(data=str(toy_path), out=str(out), trunk_epochs=3, trunk_batch=32,
                head_iterations=3, head_batch=16, head_members=3)
    base.update(kw)
    return preset("quick", **base)


def weights(run: Path) -> dict[str, torch.Tensor]:
    return load_file(str(run / "model.safetensors"))


@pytest.mark.parametrize("name", ["dirichlet", "nb"])
def test_paper_preset_gives_the_stored_reference_weights(tmp_path: Path, name: str) -> None:
    """Algorithm 1 (the paper preset) gives the weights the code before the two-phase recipe
    gave (tests/data/paper_reference.json, made with one thread; tests/reference_weights.py
    says how it is checked)."""
    ref = json.loads(REFERENCE["paper"].read_text())
    store = write_store(tmp_path / "toy.h5", make_toy(seed=0))
    threads = torch.get_num_threads()
    torch.set_num_threads(ref["threads"])
    try:
        config = preset("paper", data=str(store), out=str(tmp_path / "run"),
                        iterations=ref["iterations"], batch_size=ref["batch_size"],
                        seed=ref["seed"], checkpoint_every=ref["checkpoint_every"],
                        **ref["runs"][name])
        got = weights(train(config, tensorboard=False))
    finally:
        torch.set_num_threads(threads)
    identical = check_reference(got, ref["weights"][name])
    print(f"{identical}/{len(got)} tensors bit-identical to the reference")


@pytest.mark.parametrize("name", ["dirichlet", "nb"])
def test_quick_preset_gives_the_stored_reference_weights(tmp_path: Path, name: str) -> None:
    """The default recipe (`quick`: trunk phase, α chosen and fitted, heads) on the toy store
    gives the weights pinned in tests/data/quick_reference.json. A change to what the
    default recipe computes fails here, and updates the reference in the same commit
    (`python tests/reference_weights.py quick`) with its paired evidence in docs."""
    ref = json.loads(REFERENCE["quick"].read_text())
    assert {k: ref[k] for k in QUICK} == QUICK, "the reference was made with other options"
    got = train_quick(tmp_path, name)
    identical = check_reference(got, ref["weights"][name])
    print(f"{identical}/{len(got)} tensors bit-identical to the reference")

def test_batched_ensemble_equals_heads_trained_apart(toy_path: Path) -> None:
    """K members trained together (stacked weights, one step per move) end with the weights
    of K heads, each trained alone from the same seeds on its own episodes."""
    env = RotationEnv(toy_path, "train", "left", no_revisit=True)
    torch.manual_seed(0)
    net = DAORNetwork(env.num_classes, env.num_actions, "dirichlet", 64, dropout=0.0)
    log_b, _, feat = net.perceive_frames(env.observations)
    seeds, kw = [11, 12, 13], dict(iterations=4, batch_size=8, horizon=3, gamma=0.9, lr=1e-2,
                                   epsilon=(0.5, 0.05), epsilon_span=0.8)

    def rng(seed: int) -> RandomState:
        return RandomState.from_seed(seed, seed_global=False)

    net.replace_head(3)
    net.head.reinitialise(seeds)
    report = train_heads(net, env, log_b, feat, rngs=[rng(s) for s in seeds], **kw)
    assert report["members"] == 3 and report["episodes"] == 3 * 4 * 8
    together = net.head
    for k, seed in enumerate(seeds):
        net.replace_head(1)
        net.head.reinitialise(seed)
        train_heads(net, env, log_b, feat, rngs=[rng(seed)], **kw)
        alone = net.head
        for layer, linear in enumerate((alone.relu3, alone.relu4, alone.lu)):
            torch.testing.assert_close(together.weights[layer][k], linear.weight.T,
                                       rtol=1e-4, atol=1e-5)
            torch.testing.assert_close(together.biases[layer][k, 0], linear.bias,
                                       rtol=1e-4, atol=1e-5)
        assert not torch.equal(together.weights[2][k], together.weights[2][(k + 1) % 3])


def test_ensemble_values_actions_by_the_members_mean() -> None:
    torch.manual_seed(0)
    ensemble = ActionEnsemble(6, 4, 3, members=4, hidden=8)
    state, features = torch.rand(5, 6), torch.rand(5, 4)
    each = ensemble.members_forward(state.expand(4, 5, 6), features.expand(4, 5, 4))
    torch.testing.assert_close(ensemble(state, features), each.mean(0))
    # member k is the ActionHead that ActionHead.reinitialise(seed k) draws
    from daor.model.action_head import ActionHead

    ensemble.reinitialise([1, 2, 3, 4])
    head = ActionHead(6, 4, 3, hidden=8)
    head.reinitialise(3)
    redrawn = ensemble.members_forward(state.expand(4, 5, 6), features.expand(4, 5, 4))
    torch.testing.assert_close(redrawn[2], head(state, features))


@pytest.mark.slow
def test_trunk_phase_keeps_the_validation_best_epoch(toy_path: Path, tmp_path: Path,
                                                     monkeypatch) -> None:
    """Scripted validation NLLs 3, 1, 2: the trunk kept is the one after epoch 2."""
    from daor.train import trunk_phase

    scripted = iter([3.0, 1.0, 2.0])
    real_scores = trunk_phase.validation_scores
    monkeypatch.setattr(trunk_phase, "validation_scores",
                        lambda *a: (next(scripted), 0.5, real_scores(*a)[2]))
    seen: dict[int, dict[str, torch.Tensor]] = {}
    real = trunk_phase.train_epoch

    def spy(net, *args, **kwargs):
        out = real(net, *args, **kwargs)
        seen[len(seen) + 1] = {k: v.clone() for k, v in net.trunk.state_dict().items()}
        return out

    monkeypatch.setattr(trunk_phase, "train_epoch", spy)
    run = train(quick(toy_path, tmp_path / "r", head_iterations=1), tensorboard=False)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["trunk"]["selected_epoch"] == 2 and summary["trunk"]["validation_nll"] == 1.0
    kept = {k[len("trunk."):]: v for k, v in weights(run).items() if k.startswith("trunk.")}
    assert_same_tensors(kept, seen[2])
    assert kept.keys() == seen[3].keys() and not same_tensors(kept, seen[3])


@pytest.mark.slow
def test_killed_in_the_trunk_phase_resumes_to_the_same_run(toy_path: Path,
                                                           tmp_path: Path) -> None:
    """Cut in epoch 2 of a run checkpointed every epoch, resumed: the same weights and log
    as a run checkpointed only at the phase's end."""
    full = train(quick(toy_path, tmp_path / "full"), tensorboard=False)

    def stop_in_epoch_2(phase: str, done: int, total: int, metrics: dict) -> None:
        if phase == "trunk" and done == 5:  # step 2 of 3 of epoch 2: epoch 1's checkpoint
            raise KeyboardInterrupt

    config = quick(toy_path, tmp_path / "cut", checkpoint_seconds=0.0)
    with pytest.raises(KeyboardInterrupt):
        train(config, progress=stop_in_epoch_2, tensorboard=False)
    assert not (tmp_path / "cut" / "model.safetensors").exists()
    ckpt = load_checkpoint(tmp_path / "cut")
    assert (ckpt["phase"], ckpt["state"]["epoch"]) == ("trunk", 1)
    resumed = train(config, resume=True, tensorboard=False)
    assert_same_tensors(weights(full), weights(resumed))
    assert (full / "metrics.csv").read_text() == (resumed / "metrics.csv").read_text()


@pytest.mark.slow
@pytest.mark.parametrize("seconds", [3600.0, 0.0])
def test_checkpoints_are_spaced_in_time(toy_path: Path, tmp_path: Path, monkeypatch,
                                        seconds: float) -> None:
    """Within the trunk phase, an epoch is checkpointed once the clock says so (never the
    last: the phase's end is); after each phase, the run is, with the results so far."""
    from daor.train.context import Context

    saved: list[tuple] = []
    real = Context.save

    def spy(self, phase=None, state=None) -> None:
        saved.append((phase, (state or {}).get("epoch"), tuple(self.results)))
        real(self, phase, state)

    monkeypatch.setattr(Context, "save", spy)
    train(quick(toy_path, tmp_path / "r", checkpoint_seconds=seconds), tensorboard=False)
    between = [(None, None, ("trunk",)), (None, None, ("trunk", "values"))]
    within = [] if seconds else [("trunk", 1, ()), ("trunk", 2, ())]  # of 3 epochs
    assert saved == within + between


@pytest.mark.slow
def test_killed_in_the_value_phase_resumes_to_the_same_run(toy_path: Path, tmp_path: Path,
                                                           monkeypatch) -> None:
    from daor.train import value_phase

    full = train(quick(toy_path, tmp_path / "full"), tensorboard=False)
    real = value_phase.train_heads

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    config = quick(toy_path, tmp_path / "cut")
    monkeypatch.setattr(value_phase, "train_heads", killed)
    with pytest.raises(KeyboardInterrupt):
        train(config, tensorboard=False)
    assert not (tmp_path / "cut" / "model.safetensors").exists()
    monkeypatch.setattr(value_phase, "train_heads", real)
    resumed = train(config, resume=True, tensorboard=False)
    assert_same_tensors(weights(full), weights(resumed))
    again = train(config, resume=True, tensorboard=False)  # a finished run: nothing changes
    assert_same_tensors(weights(full), weights(again))
    assert (full / "metrics.csv").read_text() == (resumed / "metrics.csv").read_text()


def test_short_epochs_get_more_of_them_and_long_ones_stop_early(toy_path: Path) -> None:
    """With `trunk_epochs` 0 the trunk phase runs 4 epochs, or as many as give 12 steps per
    class, or stops after 32 steps per class, the milestones at the same fractions of the
    phase; a given `trunk_epochs` is used as it is."""
    from daor.run.config import TrainConfig
    from daor.train.schedules import TrunkSchedule, trunk_schedule

    frames = RotationEnv(str(toy_path), "train", "left").num_frames  # 4 classes, 192
    big = TrainConfig(trunk_batch=8)  # 24 steps per epoch: 4 epochs give 96 ≥ 48, ≤ 128
    assert trunk_schedule(big, frames, 4) == TrunkSchedule(4, 96, (48, 72), 24)  # warm-up ≤ 1/4
    short = TrainConfig(trunk_batch=64)  # 3 steps per epoch: 48 steps need 16 epochs
    schedule = trunk_schedule(short, frames, 4)
    assert schedule == TrunkSchedule(16, 48, (24, 36), 12)
    assert [schedule.lr_at(short, s) for s in (23, 24, 35, 36)] == [1e-3, 5e-4, 5e-4, 2.5e-4]
    long = TrainConfig(trunk_batch=4)  # 48 steps per epoch: 4 epochs would be 192 > 128
    cut = trunk_schedule(long, frames, 4)
    assert cut == TrunkSchedule(3, 128, (64, 96), 32)
    assert [cut.steps_in_epoch(e, 48) for e in range(4)] == [48, 48, 32, 0]
    given = TrainConfig(trunk_batch=64, trunk_epochs=3, trunk_warmup=1)
    assert trunk_schedule(given, frames, 4) == TrunkSchedule(3, 9, (6, 9), 1)
    long_phase = TrainConfig(trunk_batch=1, trunk_epochs=8)  # 1,536 steps: all 300 of it
    assert trunk_schedule(long_phase, frames, 4).warmup_steps == 300


def test_warm_up_raises_the_rate_linearly_then_keeps_the_schedule() -> None:
    from daor.run.config import TrainConfig
    from daor.train.schedules import TrunkSchedule

    schedule = TrunkSchedule(16, 48, (24, 36), 10)
    config = TrainConfig()
    assert [schedule.lr_at(config, s) for s in (0, 4, 9, 20)] == pytest.approx(
        [1e-4, 5e-4, 1e-3, 1e-3])
    assert schedule.lr_at(config, 30) == 5e-4  # past the warm-up: the milestones alone
    cold = TrunkSchedule(16, 48, (24, 36), 0)
    assert [cold.lr_at(config, s) for s in (0, 27, 45)] == [1e-3, 5e-4, 2.5e-4]


@pytest.mark.slow
def test_a_warmed_up_trunk_phase_logs_its_rates_and_resumes(toy_path: Path,
                                                           tmp_path: Path) -> None:
    """Five warm-up steps over 3-step epochs: epoch 1 ends at 3/5 of the rate, epoch 2 past
    it; a run killed in epoch 2 resumes to the same weights."""
    full = train(quick(toy_path, tmp_path / "full", trunk_warmup=5, trunk_epochs=8),
                 tensorboard=False)
    rates = [float(r["schedule/lr"]) for r in read_metrics(full)][:3]
    assert rates == pytest.approx([0.6e-3, 1e-3, 5e-4])  # then the milestone at 2
    cold = train(quick(toy_path, tmp_path / "cold", trunk_warmup=0, trunk_epochs=8),
                 tensorboard=False)
    warm, plain = weights(full), weights(cold)
    assert warm.keys() == plain.keys() and not same_tensors(warm, plain)

    def stop_in_epoch_2(phase: str, done: int, total: int, metrics: dict) -> None:
        if phase == "trunk" and done == 5:
            raise KeyboardInterrupt

    config = quick(toy_path, tmp_path / "cut", trunk_warmup=5, trunk_epochs=8,
                   checkpoint_seconds=0.0)
    with pytest.raises(KeyboardInterrupt):
        train(config, progress=stop_in_epoch_2, tensorboard=False)
    assert_same_tensors(weights(full), weights(train(config, resume=True, tensorboard=False)))


def test_the_schedules_and_the_augmentation_follow_their_config_fields() -> None:
    """`trunk_lr_decay`, `head_epsilon_span` and the augmentation's strengths are read from
    the config: known answers, and no augmentation where all three are 0."""
    from daor.run.config import TrainConfig
    from daor.train.augment import augment_as
    from daor.train.schedules import TrunkSchedule, head_epsilon

    schedule = TrunkSchedule(4, 40, (10, 20), 0)
    tenth = TrainConfig(trunk_lr_decay=0.1)
    assert [schedule.lr_at(tenth, s) for s in (9, 10, 20)] == pytest.approx([1e-3, 1e-4, 1e-5])
    assert [head_epsilon(0.5, 0.1, i, 10, 0.5) for i in (0, 2, 5, 9)] == pytest.approx(
        [0.5, 0.34, 0.1, 0.1])  # falls over the first half of 10 iterations
    images = torch.randint(0, 256, (6, 8, 8, 3), dtype=torch.uint8)
    still = TrainConfig(augment_shift=0, augment_gain=0.0, augment_offset=0.0)
    assert torch.equal(augment_as(still, images, torch.Generator().manual_seed(0)), images)
    moved = augment_as(TrainConfig(), images, torch.Generator().manual_seed(0))
    assert not torch.equal(moved, images)
    with pytest.raises(InputError, match="head_epsilon_span"):
        TrainConfig(head_epsilon_span=0.0).validate()
    from daor.train.adam import adam
    w = [torch.nn.Parameter(torch.ones(3))]
    assert type(adam(w, 1e-3)) is torch.optim.Adam
    assert type(adam(w, 1e-3, 0.1)) is torch.optim.AdamW  # trunk_weight_decay > 0
    with pytest.raises(InputError, match="trunk_label_smoothing"):
        TrainConfig(trunk_label_smoothing=1.0).validate()
