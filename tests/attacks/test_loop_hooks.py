"""The shared loop's per-step hooks (on_step, step_hooks, the live viewer's step_hook) and Ctrl-C: an
interrupt in a step, during a checkpoint write, or a real SIGINT leaves the last checkpoint intact, and a
rerun resumes to the same parameters as an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from invisible.attacks.loop import LoopSettings, StepInfo, optimise, step_hooks
from invisible.attacks.losses import PoseLoss
from invisible.attacks.noise import AdditiveNoise, Budget
from invisible.attacks.noise_attacks import universal_attack
from invisible.data.datasets import TensorImages

SETTINGS = LoopSettings(steps=9, batch_size=2, optimizer="adam", lr=0.5, checkpoint_every=2, progress=False,
                        seed=3)


def _attack(toy_net, images, checkpoint_dir=None, **kw):
    return universal_attack(toy_net, TensorImages(images), PoseLoss("suppress"), settings=SETTINGS,
                            budget=Budget("linf", 8), checkpoint_dir=checkpoint_dir, **kw)


def test_on_step_sees_every_step_and_ambient_hooks_nest(toy_net, toy_images):
    seen: list[StepInfo] = []
    outer: list[int] = []
    formation = AdditiveNoise(tuple(toy_images.shape[-2:]), budget=Budget("linf", 8))
    with step_hooks(lambda info: outer.append(info.step)):
        result = optimise(toy_net, formation, PoseLoss("suppress"), TensorImages(toy_images), SETTINGS,
                          on_step=seen.append)
    assert [i.step for i in seen] == list(range(1, 10)) and outer == list(range(1, 10))
    assert all(i.total == 9 for i in seen) and [i.epoch for i in seen] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert [i.loss for i in seen] == [r["loss"] for r in result.history]
    assert seen[0].images.shape == (2, 3, 32, 40) and not seen[0].images.requires_grad
    assert seen[-1].formation is formation and seen[-1].row["linf"] <= 8 + 1e-4
    # the formed images are the step's batch plus the (then current) perturbation, clamped to 0..255
    assert float(seen[-1].images.min()) >= 0 and float(seen[-1].images.max()) <= 255
    with step_hooks(outer.append):
        pass
    optimise(toy_net, formation, PoseLoss("suppress"), TensorImages(toy_images), LoopSettings(
        steps=1, progress=False))
    assert len(outer) == 9  # the block is over: no hook any more


def test_live_viewer_hook_shows_images_and_metrics(toy_net, toy_images):
    from invisible.viewer import LiveView, ViewerError, step_hook

    view = LiveView(port=0)
    try:
        before = view.state().updates
        with step_hooks(step_hook(every=4, view=view, name="universal")):
            _attack(toy_net, toy_images)
        state = view.state()
        assert "universal" in state.panels
        assert state.updates == before + 2 * 3  # steps 4, 8 and the last (9): a panel and the metrics each
        assert state.metrics["step"] == "9/9" and state.metrics["loss"] == pytest.approx(
            state.metrics["data_loss"])
        assert 0 < state.metrics["linf"] <= 8 + 1e-4
    finally:
        view.close()
    with pytest.raises(ViewerError, match="every must be >= 1"):
        step_hook(every=0)


def test_interrupt_in_a_step_keeps_the_last_checkpoint_and_resume_matches(toy_net, toy_images, tmp_path):
    full = _attack(toy_net, toy_images)
    lines: list[str] = []

    def ctrl_c(info: StepInfo) -> None:
        if info.step == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt), step_hooks(ctrl_c):
        _attack(toy_net, toy_images, tmp_path, log=lines.append)
    assert torch.load(tmp_path / "last.pt", weights_only=False)["step"] == 4
    assert lines[-1] == "interrupted after step 5; last.pt holds step 4, a rerun resumes there"
    rest = _attack(toy_net, toy_images, tmp_path)
    assert rest.loop.resumed_from == 4 and rest.loop.steps == 9
    torch.testing.assert_close(rest.delta, full.delta, rtol=0, atol=1e-5)


def test_interrupt_while_writing_a_checkpoint_keeps_the_previous_one(toy_net, toy_images, tmp_path,
                                                                     monkeypatch):
    from invisible import runs

    full = _attack(toy_net, toy_images)
    calls = {"n": 0}
    real_fsync = os.fsync

    def fsync(fd):  # the third checkpoint (step 6) is interrupted half-way through its write
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        real_fsync(fd)

    monkeypatch.setattr(runs.os, "fsync", fsync)
    with pytest.raises(KeyboardInterrupt):
        _attack(toy_net, toy_images, tmp_path)
    monkeypatch.setattr(runs.os, "fsync", real_fsync)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]  # no temporary left behind
    assert torch.load(tmp_path / "last.pt", weights_only=False)["step"] == 4
    rest = _attack(toy_net, toy_images, tmp_path)
    assert rest.loop.resumed_from == 4
    torch.testing.assert_close(rest.delta, full.delta, rtol=0, atol=1e-5)


_CHILD = textwrap.dedent("""
    import sys, time
    import torch
    from invisible.attacks.loop import LoopSettings, optimise
    from invisible.attacks.losses import PoseLoss
    from invisible.attacks.noise import AdditiveNoise, Budget
    from invisible.data.datasets import TensorImages
    sys.path.insert(0, sys.argv[2])
    from conftest import ToyPoseNet

    torch.set_num_threads(1)
    images = torch.rand(5, 3, 32, 40, generator=torch.Generator().manual_seed(1)) * 255
    settings = LoopSettings(steps=400, batch_size=2, optimizer="adam", lr=0.5, checkpoint_every=2,
                            progress=False, seed=3)
    def hook(info):
        print("step", info.step, flush=True)
        time.sleep(0.02)
    formation = AdditiveNoise((32, 40), budget=Budget("linf", 8))
    try:
        optimise(ToyPoseNet(), formation, PoseLoss("suppress"), TensorImages(images), settings,
                 checkpoint_dir=sys.argv[1], on_step=hook)
    except KeyboardInterrupt:
        print("interrupted", flush=True)
        sys.exit(130)
""")


def test_a_real_ctrl_c_leaves_a_checkpoint_a_rerun_resumes(toy_net, tmp_path):
    """SIGINT to a process running the loop: it exits, last.pt loads, resuming finishes like a full run."""
    here = str(Path(__file__).parent)
    # SIGINT may be inherited as ignored (a background job of a shell without job control): restore it
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(tmp_path), here], stdout=subprocess.PIPE,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
                             text=True, cwd=tmp_path, env={**os.environ, "OMP_NUM_THREADS": "1"})
    for line in child.stdout:
        if line.strip() == "step 7":
            child.send_signal(signal.SIGINT)
            break
    rest_of_output = child.stdout.read()
    assert child.wait(timeout=60) == 130 and "interrupted" in rest_of_output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]
    step = torch.load(tmp_path / "last.pt", weights_only=False)["step"]
    assert 6 <= step < 400 and step % 2 == 0
    g = torch.Generator().manual_seed(1)
    images = torch.rand(5, 3, 32, 40, generator=g) * 255
    settings = LoopSettings(steps=step + 2, batch_size=2, optimizer="adam", lr=0.5, checkpoint_every=2,
                            progress=False, seed=3)
    resumed = AdditiveNoise((32, 40), budget=Budget("linf", 8))
    r = optimise(toy_net, resumed, PoseLoss("suppress"), TensorImages(images), settings,
                 checkpoint_dir=tmp_path)
    assert r.resumed_from == step
    full = AdditiveNoise((32, 40), budget=Budget("linf", 8))
    optimise(toy_net, full, PoseLoss("suppress"), TensorImages(images), settings)
    torch.testing.assert_close(resumed.delta, full.delta, rtol=0, atol=1e-5)
