"""The one optimiser loop every attack shares: batches, epochs, budget, progress, checkpoints, resume.

An attack is parameters + an image formation + a loss + this loop. The parameters live in a
:class:`Formation` (an ``nn.Module`` whose ``forward(batch)`` returns images and whose ``project_()``
enforces the budget after each step); the loss is a callable ``loss(maps, target) -> (N,)`` such as
:class:`invisible.attacks.losses.PoseLoss`; the data is any indexable dataset of dict samples.

Determinism and resume: the order of samples in epoch ``e`` is a permutation drawn from a
``torch.Generator`` seeded with ``(seed, e)``, and each step's batch carries ``batch["seed"]`` (derived from
``seed`` and the step) for formations that draw random augmentations. A checkpoint holds the step, the
parameters, the optimiser state and the history, so stopping after step k and resuming gives the same
parameters as an uninterrupted run.

Per-step hooks: ``optimise(..., on_step=fn)`` calls ``fn(StepInfo)`` after every step (after its checkpoint),
and :func:`step_hooks` adds hooks to every loop run inside a ``with`` block (the CLI's ``--live PORT`` feeds
the live viewer this way; see :func:`invisible.viewer.step_hook`). A hook must not change the parameters.

Interruption: checkpoints are written to a temporary file and renamed, so a Ctrl-C (KeyboardInterrupt) at
any point leaves the last completed checkpoint intact, and a rerun resumes from it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from .._checks import InvisibleError, UnknownNameError
from ..runs import atomic_write_bytes

Batch = dict[str, Any]
OPTIMIZERS = ("sign", "adam", "sgd")
LR_SCHEDULES = ("constant", "cosine")


class CheckpointMismatchError(InvisibleError, ValueError):
    """A checkpoint does not fit the parameters or settings it is resumed into."""


class Formation(nn.Module):
    """Parameters plus a differentiable image formation ``forward(batch) -> images (N, 3, H, W) 0..255``.

    Subclasses hold their parameters as ``nn.Parameter`` and may override :meth:`project_` (budget,
    valid range) and :meth:`size` (numbers describing the perturbation, for progress and reports).
    """

    def project_(self) -> None:
        """Enforce constraints on the parameters in place after each optimiser step."""

    def size(self) -> dict[str, float]:
        """Scalars describing the parameters (for example L_inf and L2 of a perturbation in 0..255)."""
        return {}


class SignGradient(torch.optim.Optimizer):
    """Signed-gradient descent (IGSM / PGD step): ``p <- p - lr * sign(grad)``; lr in parameter units."""

    def __init__(self, params, lr: float = 1.0) -> None:
        super().__init__(params, {"lr": lr})

    @torch.no_grad()
    def step(self, closure=None):  # noqa: D102
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is not None:
                    p.add_(p.grad.sign(), alpha=-group["lr"])


@dataclass
class LoopSettings:
    """Settings of :func:`optimise` (all recorded in a run's config)."""

    steps: int = 100
    """Optimiser steps in total (epochs = steps * batch_size / dataset size)."""
    batch_size: int = 1
    """Samples per step; the last batch of an epoch may be smaller."""
    optimizer: str = "sign"
    """``sign`` (IGSM/PGD signed gradient), ``adam`` or ``sgd``."""
    lr: float = 1.0
    """Step size in parameter units (for noise: 0..255 pixel values per step with ``sign``)."""
    lr_schedule: str = "constant"
    """``constant`` or ``cosine``: step ``s`` (0-based) takes ``lr * (1 + cos(pi * s / steps)) / 2``, from
    ``lr`` down towards 0 at ``steps`` (:func:`scheduled_lr`). A function of the step, so a resumed run
    continues the same curve; extending ``steps`` of a cosine run stretches the rest of it."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam betas."""
    checkpoint_every: int = 50
    """Write ``checkpoints/last.pt`` every this many steps (and at the end); 0 = only at the end."""
    progress: bool = True
    """Show a tqdm progress bar."""
    seed: int = 0
    """Seeds the data order and ``batch["seed"]``."""
    shuffle: bool = True
    """Shuffle the samples in every epoch."""

    def __post_init__(self) -> None:
        if self.optimizer not in OPTIMIZERS:
            raise UnknownNameError(f"unknown optimizer {self.optimizer!r}; "
                                   f"choose one of {', '.join(OPTIMIZERS)}")
        if self.steps < 0 or self.batch_size < 1:
            raise InvisibleError(f"steps must be >= 0 and batch_size >= 1, "
                                 f"got {self.steps}, {self.batch_size}")
        if not self.lr > 0:
            raise InvisibleError(f"lr must be > 0, got {self.lr}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise UnknownNameError(f"unknown lr schedule {self.lr_schedule!r}; "
                                   f"choose one of {', '.join(LR_SCHEDULES)}")
        self.betas = tuple(self.betas)


@dataclass(frozen=True)
class LoopResult:
    """What :func:`optimise` reached: steps, final mean loss, history and throughput."""

    steps: int
    loss: float
    """Mean loss of the last step (loss + regulariser)."""
    history: list[dict[str, float]] = field(default_factory=list)
    """One row per step: step, epoch, loss, regulariser, seconds, plus :meth:`Formation.size`."""
    seconds: float = 0.0
    """Wall time of the steps run in this call (not in earlier, resumed calls)."""
    images_per_second: float = math.nan
    resumed_from: int = 0


@dataclass(frozen=True)
class StepInfo:
    """What a per-step hook sees after step ``step`` (1-based; ``total`` steps in this call's range)."""

    step: int
    total: int
    epoch: int
    loss: float
    """Mean loss of the step (loss + regulariser)."""
    row: dict[str, float]
    """The step's history row (step, epoch, loss, data_loss, regulariser, seconds, formation sizes)."""
    formation: Formation
    """The formation holding the parameters after the step (read only)."""
    images: torch.Tensor
    """The step's formed images (B, 3, H, W) RGB 0..255, detached."""
    batch: Batch


StepHook = Callable[[StepInfo], None]
_AMBIENT_HOOKS: ContextVar[tuple[StepHook, ...]] = ContextVar("invisible_step_hooks", default=())


@contextmanager
def step_hooks(*hooks: StepHook) -> Iterator[None]:
    """Call ``hooks`` after every step of every :func:`optimise` run inside the ``with`` block."""
    token = _AMBIENT_HOOKS.set(_AMBIENT_HOOKS.get() + tuple(hooks))
    try:
        yield
    finally:
        _AMBIENT_HOOKS.reset(token)


def collate(samples: Sequence[Batch]) -> Batch:
    """Stack dict samples: tensors along a new dim 0, ints into a long tensor, other values into lists."""
    out: Batch = {}
    for key in samples[0]:
        vals = [s[key] for s in samples]
        if isinstance(vals[0], torch.Tensor):
            out[key] = torch.stack(vals)
        elif isinstance(vals[0], int):
            out[key] = torch.tensor(vals, dtype=torch.long)
        else:
            out[key] = vals
    return out


def steps_per_epoch(num_samples: int, batch_size: int) -> int:
    return max(1, math.ceil(num_samples / batch_size))


def batch_indices(num_samples: int, step: int, settings: LoopSettings) -> list[int]:
    """Sample indices of step ``step`` (deterministic in ``settings.seed``, the epoch and the step)."""
    spe = steps_per_epoch(num_samples, settings.batch_size)
    epoch, k = divmod(step, spe)
    if settings.shuffle:
        g = torch.Generator().manual_seed(settings.seed * 1_000_003 + epoch)
        order = torch.randperm(num_samples, generator=g).tolist()
    else:
        order = list(range(num_samples))
    return order[k * settings.batch_size:(k + 1) * settings.batch_size]


def scheduled_lr(settings: LoopSettings, step: int) -> float:
    """The step size of 0-based ``step`` under ``settings.lr_schedule`` (see :class:`LoopSettings`)."""
    if settings.lr_schedule == "constant" or settings.steps == 0:
        return settings.lr
    return settings.lr * 0.5 * (1.0 + math.cos(math.pi * min(step, settings.steps) / settings.steps))


def _make_optimizer(params, settings: LoopSettings) -> torch.optim.Optimizer:
    if settings.optimizer == "sign":
        return SignGradient(params, lr=settings.lr)
    if settings.optimizer == "adam":
        return torch.optim.Adam(params, lr=settings.lr, betas=settings.betas)
    return torch.optim.SGD(params, lr=settings.lr)


def _to_device(batch: Batch, device: torch.device) -> Batch:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def optimise(model: nn.Module, formation: Formation, loss: Callable[..., torch.Tensor], dataset,
             settings: LoopSettings, *, checkpoint_dir: str | Path | None = None,
             regulariser: Callable[[Formation, Batch], torch.Tensor] | None = None,
             log: Callable[[str], None] | None = None, stop_after: int | None = None,
             on_step: StepHook | None = None) -> LoopResult:
    """Minimise the mean over samples of ``loss(model(formation(batch)), batch.get("target"))``.

    Args:
        model: a :class:`invisible.models.PoseNet` (frozen); anything mapping images to PoseMaps.
        formation: holds the parameters; ``formation(batch)`` gives (B, 3, H, W) images in 0..255.
        loss: per-sample loss ``(maps, target) -> (B,)``; ``target`` is ``batch["target"]`` if present.
        dataset: ``len(dataset)`` samples, ``dataset[i]`` a dict with at least ``"image"`` (3, H, W).
        settings: steps, batch size, optimiser, step size, seed, checkpointing.
        checkpoint_dir: where ``last.pt`` lives; if it holds one, the loop resumes from it.
        regulariser: optional ``(formation, batch) -> scalar`` added to the mean loss (e.g. TV).
        log: optional line logger (a run folder's ``log``).
        stop_after: stop after this global step even if ``settings.steps`` is larger (for tests of resume);
            a checkpoint is written there.
        on_step: optional hook called with a :class:`StepInfo` after every step (and the hooks of any
            enclosing :func:`step_hooks` block).

    Returns:
        :class:`LoopResult`; the optimised parameters are in ``formation``.
    """
    n = len(dataset)
    if n == 0:
        raise InvisibleError("the dataset is empty: nothing to attack")
    params = [p for p in formation.parameters() if p.requires_grad]
    if not params:
        raise InvisibleError("the formation has no trainable parameters")
    optimizer = _make_optimizer(params, settings)
    ckpt_path = Path(checkpoint_dir) / "last.pt" if checkpoint_dir is not None else None
    history: list[dict[str, float]] = []
    start = 0
    if ckpt_path is not None and ckpt_path.is_file():
        start, history = _load_checkpoint(ckpt_path, formation, optimizer, settings)
        if log:
            log(f"resumed from step {start} ({ckpt_path})")
    end = settings.steps if stop_after is None else min(settings.steps, stop_after)
    device = params[0].device
    spe = steps_per_epoch(n, settings.batch_size)
    t0 = time.perf_counter()
    seen = 0
    bar = _progress(start, end, settings.progress)
    last = history[-1]["loss"] if history else math.nan
    hooks = _AMBIENT_HOOKS.get() + ((on_step,) if on_step is not None else ())
    saved = start
    try:
        for step in range(start, end):
            ts = time.perf_counter()
            batch = collate([dataset[i] for i in batch_indices(n, step, settings)])
            batch = _to_device(batch, device)
            batch["seed"] = settings.seed * 1_000_003 + 7919 * step + 1
            optimizer.zero_grad(set_to_none=True)
            for group in optimizer.param_groups:
                group["lr"] = scheduled_lr(settings, step)
            images = formation(batch)
            per_sample = loss(model(images), batch.get("target"))
            data_term = per_sample.mean()
            reg = regulariser(formation, batch) if regulariser is not None else data_term.new_zeros(())
            total = data_term + reg
            total.backward()
            optimizer.step()
            with torch.no_grad():
                formation.project_()
            seen += images.shape[0]
            last = float(total.detach())
            row = {"step": step + 1, "epoch": step // spe, "loss": last,
                   "data_loss": float(data_term.detach()), "regulariser": float(reg.detach()),
                   "seconds": time.perf_counter() - ts, **formation.size()}
            history.append(row)
            if bar is not None:
                bar.set_postfix(loss=f"{last:.4g}")
                bar.update(1)
            done = step + 1
            if ckpt_path is not None and (done == end or (settings.checkpoint_every
                                                          and done % settings.checkpoint_every == 0)):
                _save_checkpoint(ckpt_path, done, formation, optimizer, settings, history)
                saved = done
            if log and (done == end or done % max(1, settings.checkpoint_every or 50) == 0):
                log(f"step {done}/{settings.steps} loss {last:.6g}")
            if hooks:
                info = StepInfo(done, end, row["epoch"], last, row, formation, images.detach(), batch)
                for hook in hooks:
                    hook(info)
    except KeyboardInterrupt:  # Ctrl-C: the checkpoint on disk is the last complete one (atomic writes)
        if bar is not None:
            bar.close()
        if log and ckpt_path is not None:
            log(f"interrupted after step {len(history)}; {ckpt_path.name} holds step {saved}, "
                "a rerun resumes there")
        raise
    if bar is not None:
        bar.close()
    seconds = time.perf_counter() - t0
    return LoopResult(steps=len(history), loss=last, history=history, seconds=seconds,
                      images_per_second=seen / seconds if seen and seconds > 0 else math.nan,
                      resumed_from=start)


def _progress(start: int, end: int, enabled: bool):
    if not enabled or end <= start:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=end, initial=start, desc="attack", unit="step", leave=False)


_RESUME_KEYS = ("batch_size", "optimizer", "lr", "lr_schedule", "betas", "seed", "shuffle")
_RESUME_DEFAULTS = {"lr_schedule": "constant"}
"""What a checkpoint written before a key existed meant by it."""


def _save_checkpoint(path: Path, step: int, formation: Formation, optimizer: torch.optim.Optimizer,
                     settings: LoopSettings, history: list[dict[str, float]]) -> None:
    import io

    buf = io.BytesIO()
    torch.save({"step": step, "formation": formation.state_dict(), "optimizer": optimizer.state_dict(),
                "settings": asdict(settings), "history": history}, buf)
    atomic_write_bytes(path, buf.getvalue())


def _load_checkpoint(path: Path, formation: Formation, optimizer: torch.optim.Optimizer,
                     settings: LoopSettings) -> tuple[int, list[dict[str, float]]]:
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    old = ckpt.get("settings", {})
    for key in _RESUME_KEYS:
        before = tuple(old[key]) if key == "betas" else old.get(key, _RESUME_DEFAULTS.get(key))
        if before != getattr(settings, key):
            raise CheckpointMismatchError(f"{path}: checkpoint was made with {key}={before!r}, now "
                                          f"{getattr(settings, key)!r}; use a new run folder")
    try:
        formation.load_state_dict(ckpt["formation"])
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise CheckpointMismatchError(f"{path}: parameters do not fit this attack ({first})") from None
    optimizer.load_state_dict(ckpt["optimizer"])
    return int(ckpt["step"]), list(ckpt.get("history", []))


__all__ = ["LR_SCHEDULES", "OPTIMIZERS", "Batch", "CheckpointMismatchError", "Formation", "LoopResult",
           "LoopSettings", "SignGradient", "StepHook", "StepInfo", "batch_indices", "collate", "optimise",
           "scheduled_lr", "step_hooks", "steps_per_epoch"]
