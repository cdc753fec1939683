"""The shared loop: deterministic batches, budgets, resume that reproduces an uninterrupted run."""

from __future__ import annotations

import pytest
import torch

from invisible._checks import InvisibleError, ShapeError, UnknownNameError
from invisible.attacks.loop import (
    CheckpointMismatchError,
    LoopSettings,
    SignGradient,
    batch_indices,
    optimise,
    scheduled_lr,
    steps_per_epoch,
)
from invisible.attacks.losses import PoseLoss
from invisible.attacks.noise import AdditiveNoise, Budget
from invisible.attacks.noise_attacks import attack_images, universal_attack
from invisible.data.datasets import TensorImages


def test_batch_indices_cover_each_epoch_once_and_are_seeded():
    s = LoopSettings(steps=10, batch_size=2, seed=3)
    assert steps_per_epoch(5, 2) == 3
    epoch0 = sum((batch_indices(5, k, s) for k in range(3)), [])
    epoch1 = sum((batch_indices(5, k, s) for k in range(3, 6)), [])
    assert sorted(epoch0) == sorted(epoch1) == list(range(5))
    assert epoch0 != epoch1 or epoch0 != list(range(5))
    assert batch_indices(5, 4, s) == batch_indices(5, 4, LoopSettings(steps=10, batch_size=2, seed=3))
    assert batch_indices(5, 0, LoopSettings(batch_size=5, shuffle=False)) == [0, 1, 2, 3, 4]


def test_settings_errors():
    with pytest.raises(UnknownNameError, match="unknown optimizer 'rmsprop'"):
        LoopSettings(optimizer="rmsprop")
    with pytest.raises(InvisibleError, match="lr must be > 0"):
        LoopSettings(lr=0)
    with pytest.raises(UnknownNameError, match="unknown lr schedule 'step'; choose one of constant, cosine"):
        LoopSettings(lr_schedule="step")
    with pytest.raises(UnknownNameError, match="unknown budget norm"):
        Budget("l1")


def test_budget_projection_linf_l2_and_valid_range():
    d = torch.randn(3, 3, 8, 8) * 50
    Budget("linf", 4).project_(d)
    assert d.abs().max() <= 4
    d = torch.randn(3, 3, 8, 8) * 50
    Budget("l2", 10).project_(d)
    torch.testing.assert_close(d.flatten(1).norm(dim=1), torch.full((3,), 10.0))
    clean = torch.full((1, 3, 16, 16), 250.0)
    f = AdditiveNoise((16, 16), clean=clean, budget=Budget("linf", 16))
    with torch.no_grad():
        f.delta.fill_(16.0)
    f.project_()
    assert f.delta.max() == 5.0  # 250 + 5 = 255


def test_mask_restricts_the_change(toy_net, toy_images):
    mask = torch.zeros(1, 1, 32, 40)
    mask[..., :16, :] = 1
    attack = attack_images(toy_net, toy_images[:2], PoseLoss("suppress"), mask=mask,
                           settings=LoopSettings(steps=3, batch_size=2, progress=False))
    adv = attack.apply(toy_images[:2])
    assert torch.equal(adv[..., 16:, :], toy_images[:2, :, 16:, :])
    assert (adv[..., :16, :] - toy_images[:2, :, :16, :]).abs().max() > 0
    assert (adv - toy_images[:2]).abs().max() <= 16 + 1e-4
    with pytest.raises(ShapeError, match=r"mask: expected \(N or 1, 1, 32, 40\)"):
        attack_images(toy_net, toy_images[:1], mask=torch.ones(1, 1, 8, 8))


def test_sign_step_is_igsm():
    p = torch.nn.Parameter(torch.tensor([1.0, -2.0, 0.0]))
    p.grad = torch.tensor([0.3, -5.0, 0.0])
    SignGradient([p], lr=0.5).step()
    assert p.tolist() == [0.5, -1.5, 0.0]


@pytest.mark.parametrize("optimizer", ["adam", "sign"])
def test_resume_reproduces_an_uninterrupted_run(toy_net, toy_images, tmp_path, optimizer):
    data = TensorImages(toy_images)
    settings = LoopSettings(steps=7, batch_size=2, optimizer=optimizer, lr=0.5, checkpoint_every=2,
                            progress=False, seed=5)
    full = universal_attack(toy_net, data, PoseLoss("suppress"), settings=settings, budget=Budget("linf", 8))
    run = tmp_path / optimizer
    part = universal_attack(toy_net, data, PoseLoss("suppress"), settings=settings, budget=Budget("linf", 8),
                            checkpoint_dir=run, stop_after=3)
    assert part.loop.steps == 3 and (run / "last.pt").is_file()
    rest = universal_attack(toy_net, data, PoseLoss("suppress"), settings=settings, budget=Budget("linf", 8),
                            checkpoint_dir=run)
    assert rest.loop.resumed_from == 3 and rest.loop.steps == 7
    torch.testing.assert_close(rest.delta, full.delta, rtol=0, atol=1e-5)
    assert [r["loss"] for r in rest.loop.history] == pytest.approx([r["loss"] for r in full.loop.history])
    # finished: a third call does nothing and keeps the result
    again = universal_attack(toy_net, data, PoseLoss("suppress"), settings=settings, budget=Budget("linf", 8),
                             checkpoint_dir=run)
    assert again.loop.resumed_from == 7
    torch.testing.assert_close(again.delta, full.delta, rtol=0, atol=1e-5)


def test_resume_refuses_other_settings_or_shapes(toy_net, toy_images, tmp_path):
    data = TensorImages(toy_images)
    s = LoopSettings(steps=2, batch_size=2, progress=False)
    universal_attack(toy_net, data, settings=s, checkpoint_dir=tmp_path)
    with pytest.raises(CheckpointMismatchError, match="batch_size=2, now 3"):
        universal_attack(toy_net, data, settings=LoopSettings(steps=2, batch_size=3, progress=False),
                         checkpoint_dir=tmp_path)
    with pytest.raises(CheckpointMismatchError, match="parameters do not fit"):
        universal_attack(toy_net, TensorImages(toy_images[..., :24, :24]), settings=s,
                         checkpoint_dir=tmp_path)


def test_optimise_lowers_the_loss_and_reports_sizes(toy_net, toy_images):
    f = AdditiveNoise((32, 40), budget=Budget("linf", 32))
    r = optimise(toy_net, f, PoseLoss("suppress"), TensorImages(toy_images),
                 LoopSettings(steps=6, batch_size=5, optimizer="adam", lr=4.0, progress=False))
    assert r.history[-1]["data_loss"] < r.history[0]["data_loss"]
    assert 0 < r.history[-1]["linf"] <= 32 and r.images_per_second > 0
    with pytest.raises(InvisibleError, match="dataset is empty"):
        optimise(toy_net, f, PoseLoss(), TensorImages(toy_images[:0]), LoopSettings())


def test_jitter_moves_the_pattern_in_training_only_and_resumes(toy_net, toy_images, tmp_path):
    from invisible.attacks.noise import Jitter

    jitter = Jitter(scale=(0.8, 1.2), angle=20.0, shift=4.0)
    f = AdditiveNoise((32, 40), budget=Budget("linf", 8), jitter=jitter)
    with torch.no_grad():
        f.delta.uniform_(-8, 8)
    batch = {"image": toy_images[:1]}
    plain = f(batch)
    assert torch.allclose(plain, (toy_images[:1] + f.delta).clamp(0, 255))
    assert not torch.allclose(f({**batch, "seed": 3}), plain)
    torch.testing.assert_close(f({**batch, "seed": 3}), f({**batch, "seed": 3}))
    data = TensorImages(toy_images)
    s = LoopSettings(steps=4, batch_size=2, optimizer="adam", lr=0.5, progress=False)
    full = universal_attack(toy_net, data, settings=s, jitter=jitter)
    universal_attack(toy_net, data, settings=s, jitter=jitter, checkpoint_dir=tmp_path, stop_after=2)
    rest = universal_attack(toy_net, data, settings=s, jitter=jitter, checkpoint_dir=tmp_path)
    torch.testing.assert_close(rest.delta, full.delta, rtol=0, atol=1e-5)
    with pytest.raises(InvisibleError, match="universal pattern"):
        AdditiveNoise((32, 40), count=2, jitter=jitter)


def test_cosine_schedule_values_and_the_steps_it_takes(toy_net, toy_images):
    s = LoopSettings(steps=4, lr=2.0, lr_schedule="cosine")
    assert [scheduled_lr(s, k) for k in range(4)] == pytest.approx([2.0, 1.0 + 2**-0.5, 1.0, 1.0 - 2**-0.5])
    assert scheduled_lr(LoopSettings(steps=4, lr=2.0), 3) == 2.0
    # a sign step moves every pixel it does not clip by exactly the step's size
    f = AdditiveNoise((32, 40), budget=Budget("linf", 255))
    deltas = [f.delta.detach().clone()]
    optimise(toy_net, f, PoseLoss("suppress"), TensorImages(toy_images[:1]),
             LoopSettings(steps=4, batch_size=1, optimizer="sign", lr=2.0, lr_schedule="cosine",
                          progress=False),
             on_step=lambda info: deltas.append(info.formation.delta.detach().clone()))
    moves = [float((b - a).abs().max()) for a, b in zip(deltas, deltas[1:], strict=False)]
    assert moves == pytest.approx([scheduled_lr(s, k) for k in range(4)], rel=1e-5)


def test_cosine_resume_and_checkpoints_from_before_the_schedule(toy_net, toy_images, tmp_path):
    data = TensorImages(toy_images)
    cos = LoopSettings(steps=6, batch_size=2, optimizer="adam", lr=3.0, lr_schedule="cosine",
                       checkpoint_every=2, progress=False, seed=2)
    def run(settings, folder=None, **kw):
        f = AdditiveNoise((32, 40), budget=Budget("linf", 16))
        return optimise(toy_net, f, PoseLoss("suppress"), data, settings, checkpoint_dir=folder, **kw)

    full = run(cos)
    run(cos, tmp_path / "cos", stop_after=3)
    rest = run(cos, tmp_path / "cos")
    assert rest.resumed_from == 3
    assert [r["loss"] for r in rest.history] == pytest.approx([r["loss"] for r in full.history])
    # a checkpoint written before lr_schedule existed meant a constant step size
    const = LoopSettings(steps=4, batch_size=2, progress=False)
    run(const, tmp_path / "old", stop_after=2)
    ckpt_path = tmp_path / "old" / "last.pt"
    ckpt = torch.load(ckpt_path, weights_only=False)
    del ckpt["settings"]["lr_schedule"]
    torch.save(ckpt, ckpt_path)
    with pytest.raises(CheckpointMismatchError, match="lr_schedule='constant', now 'cosine'"):
        run(LoopSettings(steps=4, batch_size=2, progress=False, lr_schedule="cosine"), tmp_path / "old")
    r = run(const, tmp_path / "old")
    assert r.resumed_from == 2 and r.steps == 4
