"""Run folders of the 2D noise attacks: ``invisible attack single|masked|universal|invisible`` and
``invisible evaluate universal``.

Each run writes (see :mod:`invisible.runs`):
    - ``artifacts/delta.npy`` (the applied perturbation, (K, 3, H, W) float32 in 0..255 units) and
      ``artifacts/delta.png`` (it visualised: grey = 0, saturated = +-max), ``artifacts/adversarial_*.png``;
    - ``figures/before_after_*.png``: clean | perturbation | attacked, skeletons drawn (thesis figures
      4.15-4.23),
      ``figures/loss.png``, ``figures/metrics_boxplot.png`` (the metric distribution on the test images);
    - ``metrics.json`` (aggregated + per image + the attack's own report: loss reached, perturbation size,
      images/second) and ``metrics.csv`` (one row per image);
    - ``checkpoints/last.pt``; rerunning the same command resumes from it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError, ShapeError
from ..attacks.loop import LoopSettings
from ..attacks.losses import PoseLoss
from ..attacks.noise import Budget
from ..attacks.noise_attacks import Evaluation, NoiseAttack, attack_images, evaluate_attack, universal_attack
from ..attacks.robustness import SweepResult, robustness_sweep
from ..data.datasets import TensorImages
from ..data.images import ImageError, resize, save_image
from ..pose.skeleton import JOINTS, NUM_JOINTS, joint_index
from ..runs import RunFolder
from ..viz.skeleton import draw_people

FIGURES_PER_RUN = 8
"""Before/after drawings written per run (the first images)."""


# --- inputs -------------------------------------------------------------------------------------------


def load_mask(path: str | Path, size: tuple[int, int]) -> torch.Tensor:
    """A PNG mask (white = may change) resized to ``size`` = (H, W) as a (1, 1, H, W) float 0/1 tensor."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise ImageError(f"{path}: no such mask file")
    try:
        with Image.open(path) as im:
            grey = im.convert("L").resize((size[1], size[0]), Image.NEAREST)
    except (UnidentifiedImageError, OSError) as exc:
        raise ImageError(f"{path}: not a readable mask image ({exc}); pass a black/white PNG") from None
    mask = torch.from_numpy((np.asarray(grey) > 127).astype(np.float32))[None, None]
    if not mask.any():
        raise ImageError(f"{path}: the mask is all black; white marks where the image may change")
    return mask


def load_pose(path: str | Path) -> tuple[np.ndarray, tuple[int, int] | None]:
    """A target pose file -> ((P, 18, 3) joints x, y, 1 (NaN where absent), the (H, W) it refers to or None).

    Format (JSON)::

        {"size": [H, W], "people": [{"Nose": [x, y], "Neck": [x, y], ...}, ...]}

    Joint names are :data:`~invisible.pose.skeleton.JOINTS`; coordinates are pixels of an image of
    ``size`` (x right, y down); they are rescaled to the attacked size.
    """
    path = Path(path)
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise InvisibleError(f"{path}: no such pose file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InvisibleError(f"{path}: not JSON ({exc})") from None
    people = doc.get("people") if isinstance(doc, dict) else None
    if not isinstance(people, list) or not people:
        raise InvisibleError(f"{path}: expected "
                             '{"size": [H, W], "people": [{"Nose": [x, y], ...}]}')
    out = np.full((len(people), NUM_JOINTS, 3), np.nan)
    out[..., 2] = 0
    for p, person in enumerate(people):
        for name, xy in person.items():
            j = joint_index(name)
            if not (isinstance(xy, list | tuple) and len(xy) == 2):
                raise InvisibleError(f"{path}: joint {name} must be [x, y], got {xy!r}")
            out[p, j] = (float(xy[0]), float(xy[1]), 1.0)
    size = doc.get("size")
    return out, (tuple(int(v) for v in size) if size else None)


def pose_to_dict(joints: np.ndarray, size: tuple[int, int]) -> dict:
    """(P, 18, 3) joints -> the :func:`load_pose` JSON layout (present joints only)."""
    people = [{JOINTS[j]: [round(float(p[j, 0]), 2), round(float(p[j, 1]), 2)]
               for j in range(NUM_JOINTS) if np.isfinite(p[j, 0]) and p[j, 2] > 0} for p in joints]
    return {"size": list(size), "people": people}


def scale_pose(joints: np.ndarray, src: tuple[int, int] | None, dst: tuple[int, int]) -> np.ndarray:
    out = joints.copy()
    if src is not None:
        out[..., 0] *= dst[1] / src[1]
        out[..., 1] *= dst[0] / src[0]
    return out


# --- figures ------------------------------------------------------------------------------------------


def visualise_delta(delta: torch.Tensor) -> torch.Tensor:
    """(3, H, W) perturbation in 0..255 units -> an image: 127.5 + 127.5 * delta / max|delta|."""
    m = float(delta.abs().max())
    return (127.5 + 127.5 * delta / m) if m > 0 else torch.full_like(delta, 127.5)


def before_after(clean: torch.Tensor, attacked: torch.Tensor, delta: torch.Tensor, clean_people,
                 attacked_people) -> torch.Tensor:
    """(3, H, 3W) figure: clean with its skeletons | the perturbation | attacked with its skeletons."""
    return torch.cat([draw_people(clean, clean_people), visualise_delta(delta),
                      draw_people(attacked, attacked_people)], dim=-1)


def _plot(path: Path, draw) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    draw(ax)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def loss_figure(history: Sequence[dict], path: Path) -> None:
    def draw(ax):
        ax.plot([r["step"] for r in history], [r["loss"] for r in history])
        ax.set_xlabel("step")
        ax.set_ylabel("loss (mean over batch)")
        ax.set_yscale("symlog")
    _plot(path, draw)


def boxplot_figure(evaluation: Evaluation, path: Path, title: str) -> None:
    names = ("joint_ratio", "total_fail", "distance_clean", "distance_gt", "pck_attacked")
    cols = {n: [getattr(m, n) for m in evaluation.metrics] for n in names}
    cols = {n: [v for v in vals if np.isfinite(v)] for n, vals in cols.items()}
    cols = {n: v for n, v in cols.items() if v}

    def draw(ax):
        ax.boxplot(list(cols.values()), tick_labels=list(cols.keys()))
        ax.set_title(title)
        ax.set_ylabel("per-image value")
    _plot(path, draw)


def sweep_figure(sweep: SweepResult, path: Path) -> None:
    def draw(ax):
        ax.plot(sweep.values, sweep.success, marker="o")
        ax.set_xlabel(sweep.kind)
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"robustness to {sweep.kind}")
    _plot(path, draw)


# --- runs ---------------------------------------------------------------------------------------------


def _report(attack: NoiseAttack) -> dict:
    r = attack.loop
    size = attack.formation.size()
    return {"steps": r.steps, "loss": r.loss, "first_loss": r.history[0]["loss"] if r.history else None,
            "linf": size.get("linf"), "l2": size.get("l2"), "seconds": r.seconds,
            "images_per_second": r.images_per_second, "resumed_from": r.resumed_from}


def _write_results(run: RunFolder, attack: NoiseAttack, evaluation: Evaluation, dataset, title: str,
                   extra: dict, names: Sequence[str] | None = None) -> dict:
    delta = attack.delta.cpu()
    run.save_npy("delta.npy", delta.numpy().astype(np.float32))
    save_image(visualise_delta(delta[0]), run.artifacts / "delta.png")
    count = min(FIGURES_PER_RUN, len(dataset))
    for i in range(count):
        s = dataset[i]
        name = names[i] if names else f"{i:04d}"
        x = s["image"][None].to(attack.formation.delta.device)
        masks = s["mask"][None] if "mask" in s else None
        idx = torch.tensor([s["index"]]) if attack.formation.count > 1 else None
        adv = attack.apply(x, masks, idx)[0].cpu()
        d = adv - s["image"]
        fig = before_after(s["image"], adv, d, evaluation.clean_people[i], evaluation.attacked_people[i])
        save_image(fig, run.figures / f"before_after_{name}.png")
        if names:
            save_image(adv, run.artifacts / f"adversarial_{name}.png")
    loss_figure(attack.loop.history, run.figures / "loss.png")
    boxplot_figure(evaluation, run.figures / "metrics_boxplot.png", title)
    rows = evaluation.rows()
    if names:
        for r, n in zip(rows, names, strict=True):
            r["name"] = n
    summary = {"attack": _report(attack), "summary": evaluation.summary(), **extra, "per_image": rows}
    run.write_csv("metrics.csv", rows)
    run.write_csv("history.csv", attack.loop.history)
    run.write_json("metrics.json", summary)
    return summary


def run_single(model, images: torch.Tensor, names: Sequence[str], out: str | Path, config: dict, *,
               loss: PoseLoss, target: torch.Tensor | None, target_people: np.ndarray | None,
               mask: torch.Tensor | None, budget: Budget, settings: LoopSettings,
               decode_settings: str = "tf_pose", radius: float = 30.0, target_radius: float = 10.0,
               init: str = "zeros", generator: torch.Generator | None = None) -> dict:
    """A per-image attack (targeted, suppression or masked) on (N, 3, H, W) images; writes the run folder.

    ``init="uniform"`` (seeded by ``generator``) is PGD's random start inside the budget; ``zeros`` is IGSM.
    Returns the ``metrics.json`` content.
    """
    run = RunFolder(out, config, resume_ignore=("steps",))
    attack = attack_images(model, images, loss, target=target, mask=mask, budget=budget, settings=settings,
                           init=init, generator=generator, checkpoint_dir=run.checkpoints, log=run.log)
    data = TensorImages(images)
    evaluation = evaluate_attack(model, attack, data, decode_settings=decode_settings, radius=radius,
                                 target_people=target_people, target_radius=target_radius)
    extra = {}
    if target_people is not None:
        run.write_json("artifacts/target_pose.json", pose_to_dict(target_people, tuple(images.shape[-2:])))
        extra["target_radius"] = target_radius
    summary = _write_results(run, attack, evaluation, data, "single-image attack", extra, names)
    run.log(f"done: loss {attack.loop.loss:.6g}, total-fail {summary['summary']['total_fail']['mean']:.3f}")
    return summary


def run_universal(model, train, test, out: str | Path, config: dict, *, loss: PoseLoss,
                  target: torch.Tensor | None, target_people: np.ndarray | None, mask: torch.Tensor | None,
                  budget: Budget, settings: LoopSettings, decode_settings: str = "tf_pose",
                  radius: float = 30.0, target_radius: float = 10.0, sweep: bool = False,
                  eval_batch: int = 8, init: str = "zeros", generator: torch.Generator | None = None,
                  jitter=None) -> dict:
    """Train a universal perturbation on ``train``, evaluate it on the held-out ``test``; write the run.

    With ``sweep`` also writes the robustness sweeps (``sweep_<kind>.csv``, ``figures/sweep_<kind>.png``).
    ``init``/``generator``: the perturbation's start (``zeros`` or ``uniform`` in the budget, seeded);
    ``jitter``: optional :class:`~invisible.attacks.noise.Jitter` during training.
    """
    if len(test) == 0:
        raise ShapeError("the test split is empty: use a larger dataset or --test-fraction")
    run = RunFolder(out, config, resume_ignore=("steps", "epochs"))
    run.log(f"train {len(train)} images, test {len(test)} images")
    attack = universal_attack(model, train, loss, target=target, mask=mask, budget=budget, settings=settings,
                              init=init, generator=generator, checkpoint_dir=run.checkpoints, log=run.log,
                              jitter=jitter)
    evaluation = evaluate_attack(model, attack, test, batch_size=eval_batch, decode_settings=decode_settings,
                                 radius=radius, target_people=target_people, target_radius=target_radius)
    extra: dict = {"train_images": len(train), "test_images": len(test)}
    if target_people is not None:
        size = tuple(attack.delta.shape[-2:])
        run.write_json("artifacts/target_pose.json", pose_to_dict(target_people, size))
        extra["target_radius"] = target_radius
    if sweep:
        extra["robustness"] = write_sweeps(run, model, attack, test, target_people, target_radius,
                                           decode_settings, eval_batch)
    summary = _write_results(run, attack, evaluation, test, "universal attack (test split)", extra)
    fail = summary["summary"]["total_fail"]["mean"]
    run.log(f"done: loss {attack.loop.loss:.6g}, test total-fail {fail:.3f}")
    return summary


SWEEPS = {
    "scale": [0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0],
    "rotation": [0, 30, 60, 90, 120, 150, 180, 210, 240, 270, 300, 330],
    "translation": [-64, -32, -16, 0, 16, 32, 64],
}
"""Default sweep values: scale factors, rotation in degrees, horizontal translation in pixels."""


def write_sweeps(run: RunFolder, model, attack: NoiseAttack, data, target_people, target_radius: float,
                 decode_settings: str, batch_size: int, kinds: Sequence[str] = tuple(SWEEPS)) -> dict:
    """Robustness sweeps of a universal pattern; one CSV + figure per kind; returns {kind: summary}."""
    out = {}
    for kind in kinds:
        sweep = robustness_sweep(model, attack, data, kind, SWEEPS[kind], target_people=target_people,
                                 target_radius=target_radius, decode_settings=decode_settings,
                                 batch_size=batch_size)
        run.write_csv(f"sweep_{kind}.csv", sweep.rows())
        sweep_figure(sweep, run.figures / f"sweep_{kind}.png")
        out[kind] = {"values": list(sweep.values), "success": list(sweep.success),
                     "surviving_range": sweep.surviving_range()}
        run.log(f"sweep {kind}: surviving range {sweep.surviving_range()}")
    return out


def resize_images(images: Sequence[torch.Tensor], size: tuple[int, int]) -> torch.Tensor:
    return torch.stack([resize(im, size) for im in images])


__all__ = ["FIGURES_PER_RUN", "SWEEPS", "before_after", "load_mask", "load_pose", "pose_to_dict",
           "resize_images", "run_single", "run_universal", "scale_pose", "visualise_delta", "write_sweeps"]


# --- command entry points (plain values in; the CLI only declares options) -----------------------------


def _loss(loss: str | None, has_target: bool, part: str, background: str) -> PoseLoss:
    kind = loss or ("target" if has_target else "suppress")
    if kind == "target" and not has_target:
        raise InvisibleError("--loss target needs --target-image or --target-pose")
    return PoseLoss(kind, part=part, background=background)


def _targets(model, size: tuple[int, int], target_image: Path | None, target_pose: Path | None,
             decode_settings: str):
    """(target maps (1, 57, h, w), target people (P, 18, 3)) from an image or a pose file, or (None, None)."""
    from ..attacks.noise_attacks import detect_joints, target_maps_from_image
    from ..data.images import load_image
    from ..pose.targets import render_pose_maps

    if target_image is not None and target_pose is not None:
        raise InvisibleError("give --target-image or --target-pose, not both")
    if target_image is not None:
        maps = target_maps_from_image(model, load_image(target_image), size)
        people = detect_joints(model, resize(load_image(target_image)[None], size), decode_settings)[0]
        if len(people) == 0:
            raise InvisibleError(f"{target_image}: the network finds no person in the target image")
        return maps.concat(), people
    if target_pose is not None:
        joints, src = load_pose(target_pose)
        joints = scale_pose(joints, src, size)
        maps = render_pose_maps(torch.tensor(joints, dtype=torch.float32), size)
        return maps.concat(), joints
    return None, None


def _size(text: str) -> tuple[int, int]:
    from ..data.images import parse_size

    return parse_size(text)


def attack_single_command(images: Sequence[Path], *, out: Path, model_name: str, weights: Path | None,
                          size: str, target_image: Path | None, target_pose: Path | None, mask: Path | None,
                          loss: str | None, part: str, background: str, steps: int, step_size: float,
                          eps: float, norm: str, optimizer: str, seed: int, decode_settings: str,
                          radius: float, target_radius: float, command: str = "single",
                          init: str = "zeros", progress: bool = True) -> dict:
    """``invisible attack single|masked``: see :func:`run_single`. Images are resized to ``size``."""
    from ..data.images import load_image
    from ..models import load_model
    from ..pose.settings import DecodeSettings

    if not images:
        raise InvisibleError("give one or more IMAGE files")
    DecodeSettings.preset(decode_settings)
    hw = _size(size)
    model = load_model(model_name, weights)
    batch = resize_images([load_image(p) for p in images], hw)
    target, target_people = _targets(model, hw, target_image, target_pose, decode_settings)
    pose_loss = _loss(loss, target is not None, part, background)
    m = load_mask(mask, hw) if mask is not None else None
    budget = Budget(norm, eps)
    settings = LoopSettings(steps=steps, batch_size=len(images), optimizer=optimizer, lr=step_size, seed=seed,
                            progress=progress)
    config = {"command": f"attack {command}", "images": [str(p) for p in images], "size": list(hw),
              "model": model_name, "weights": str(weights) if weights else None,
              "target_image": str(target_image) if target_image else None,
              "target_pose": str(target_pose) if target_pose else None, "mask": str(mask) if mask else None,
              "loss": {"kind": pose_loss.kind, "part": part, "background": background},
              "budget": {"norm": norm, "eps": eps}, "init": init, "steps": steps,
              "loop": {k: v for k, v in vars(settings).items() if k not in ("steps", "progress")},
              "decode_settings": decode_settings, "radius": radius, "target_radius": target_radius}
    if init not in ("zeros", "uniform"):
        raise InvisibleError(f"unknown --init {init!r}; choose zeros (IGSM) or uniform (PGD random start)")
    names = [Path(p).stem for p in images]
    names = [f"{i:02d}_{n}" for i, n in enumerate(names)] if len(set(names)) < len(names) else names
    return run_single(model, batch, names, out, config, loss=pose_loss, target=target,
                      target_people=target_people, mask=m, budget=budget, settings=settings,
                      decode_settings=decode_settings, radius=radius, target_radius=target_radius,
                      init=init, generator=torch.Generator().manual_seed(seed))


def build_datasets(*, images: Path | None, coco: Path | None, coco_images: Path | None,
                   test_images: Path | None, size: tuple[int, int], test_fraction: float, seed: int,
                   max_images: int | None, rendered: Path | None = None, clothing_mask: bool = False):
    """(train, test) datasets from an image folder, a COCO person subset or a rendered people dataset.

    Folders and COCO are split by ``seed`` (``test_fraction`` held out) unless a separate ``test_images``
    folder is given; a rendered people dataset brings its own train/test split (``split.json``, unseen
    samples) unless ``test_images`` is given: then all of it trains and the test split is that folder (a
    second rendered dataset, e.g. of other people and poses, with its ground truth; or plain images), and
    ``clothing_mask`` restricts the pattern to each image's T-shirt mask."""
    from ..data.datasets import CocoPersons, ImageFolder, PeopleSamples, Subset, split_indices

    if sum(v is not None for v in (images, coco, rendered)) != 1:
        raise InvisibleError("give exactly one data source: --images DIR, --coco JSON (with --coco-images) "
                             "or --rendered DIR")
    if clothing_mask and rendered is None:
        raise InvisibleError("--clothing-mask needs --rendered DIR (its T-shirt masks)")
    if rendered is not None:
        from ..data.people import RenderedPeople

        if test_images is None:
            parts = [PeopleSamples(RenderedPeople(rendered, split), size, clothing_mask)
                     for split in ("train", "test")]
        elif (Path(test_images) / "split.json").is_file():  # another rendered dataset: unseen people
            parts = [PeopleSamples(RenderedPeople(root, "all"), size, clothing_mask)
                     for root in (rendered, test_images)]
        else:
            parts = [PeopleSamples(RenderedPeople(rendered, "all"), size, clothing_mask),
                     ImageFolder(test_images, size)]
        if max_images is not None:
            parts = [Subset(p, range(min(max_images, len(p)))) for p in parts]
        return parts[0], parts[1]
    if coco is not None:
        if coco_images is None:
            raise InvisibleError("--coco needs --coco-images DIR (the folder with the images)")
        full = CocoPersons(coco, coco_images, size, max_images=max_images)
    else:
        full = ImageFolder(images, size)
        if max_images is not None:
            full = Subset(full, range(min(max_images, len(full))))
    if test_images is not None:
        return full, ImageFolder(test_images, size)
    train_idx, test_idx = split_indices(len(full), test_fraction, seed)
    return Subset(full, train_idx), Subset(full, test_idx)


def attack_universal_command(*, out: Path, model_name: str, weights: Path | None, images: Path | None,
                             coco: Path | None, coco_images: Path | None, test_images: Path | None,
                             size: str, test_fraction: float, max_images: int | None, mask: Path | None,
                             loss: str | None, part: str, background: str, epochs: int, steps: int | None,
                             batch_size: int, lr: float, eps: float, norm: str, optimizer: str, init: str,
                             seed: int, decode_settings: str, radius: float, sweep: bool, invisible: bool,
                             target_image: Path | None = None, target_pose: Path | None = None,
                             target_radius: float = 10.0, jitter_scale: str = "1,1",
                             jitter_angle: float = 0.0, jitter_shift: float = 0.0,
                             rendered: Path | None = None, clothing_mask: bool = False,
                             progress: bool = True) -> dict:
    """``invisible attack universal|invisible``: train on the train split, report on the test split.

    ``jitter_scale`` ("MIN,MAX"), ``jitter_angle`` (degrees) and ``jitter_shift`` (pixels) turn on
    expectation over placement during training (:class:`~invisible.attacks.noise.Jitter`).
    """
    from ..attacks.noise import Jitter
    from ..models import load_model
    from ..pose.settings import DecodeSettings

    DecodeSettings.preset(decode_settings)
    hw = _size(size)
    if invisible and (target_image is not None or target_pose is not None):
        raise InvisibleError("'attack invisible' takes no target; use 'attack universal' for a target pose")
    if not invisible and target_image is None and target_pose is None:
        raise InvisibleError("'attack universal' needs --target-image or --target-pose "
                             "(for no pose at all use 'attack invisible')")
    model = load_model(model_name, weights)
    train, test = build_datasets(images=images, coco=coco, coco_images=coco_images, test_images=test_images,
                                 size=hw, test_fraction=test_fraction, seed=seed, max_images=max_images,
                                 rendered=rendered, clothing_mask=clothing_mask)
    target, target_people = _targets(model, hw, target_image, target_pose, decode_settings)
    pose_loss = _loss(loss, target is not None, part, background)
    total = steps if steps is not None else epochs * math.ceil(len(train) / batch_size)
    settings = LoopSettings(steps=total, batch_size=batch_size, optimizer=optimizer, lr=lr, seed=seed,
                            progress=progress)
    m = load_mask(mask, hw) if mask is not None else None
    generator = torch.Generator().manual_seed(seed)
    try:
        lo, hi = (float(v) for v in jitter_scale.split(","))
    except ValueError:
        raise InvisibleError(f"--jitter-scale {jitter_scale!r}: expected MIN,MAX, e.g. 0.75,1.5") from None
    jitter = Jitter((lo, hi), jitter_angle, jitter_shift)
    config = {"command": "attack invisible" if invisible else "attack universal",
              "data": {"images": images, "coco": coco, "coco_images": coco_images, "test_images": test_images,
                       "rendered": rendered, "clothing_mask": clothing_mask,
                       "size": list(hw), "test_fraction": test_fraction, "max_images": max_images,
                       "train_count": len(train), "test_count": len(test)},
              "model": model_name, "weights": str(weights) if weights else None,
              "target_image": target_image, "target_pose": target_pose, "mask": mask,
              "loss": {"kind": pose_loss.kind, "part": part, "background": background},
              "budget": {"norm": norm, "eps": eps}, "init": init, "epochs": epochs, "steps": total,
              "loop": {k: v for k, v in vars(settings).items() if k not in ("steps", "progress")},
              "decode_settings": decode_settings, "radius": radius, "target_radius": target_radius,
              "sweep": sweep, "jitter": {"scale": [lo, hi], "angle": jitter_angle, "shift": jitter_shift}}
    return run_universal(model, train, test, out, config, loss=pose_loss, target=target,
                         target_people=target_people, mask=m, budget=Budget(norm, eps), settings=settings,
                         decode_settings=decode_settings, radius=radius, target_radius=target_radius,
                         sweep=sweep, init=init, generator=generator, jitter=jitter)


def load_universal_run(run_dir: Path, device: str | torch.device = "cpu") -> tuple[dict, NoiseAttack]:
    """(config, attack) of a finished ``attack universal|invisible`` run folder (delta from artifacts)."""
    import yaml

    from ..attacks.loop import LoopResult
    from ..attacks.noise import AdditiveNoise

    run_dir = Path(run_dir)
    cfg_path, delta_path = run_dir / "config.yaml", run_dir / "artifacts" / "delta.npy"
    if not cfg_path.is_file() or not delta_path.is_file():
        raise InvisibleError(f"{run_dir}: not a finished universal attack run (needs config.yaml and "
                             "artifacts/delta.npy); run 'invisible attack universal|invisible' first")
    config = yaml.safe_load(cfg_path.read_text())
    if config.get("command") not in ("attack universal", "attack invisible"):
        raise InvisibleError(f"{run_dir}: made by {config.get('command')!r}, not a universal attack")
    delta = torch.from_numpy(np.load(delta_path)).float().to(device)
    budget = Budget(config["budget"]["norm"], config["budget"]["eps"])
    formation = AdditiveNoise(tuple(delta.shape[-2:]), count=1, budget=budget).to(device)
    with torch.no_grad():
        formation.delta.copy_(delta)
    return config, NoiseAttack(formation, LoopResult(steps=0, loss=float("nan")))


NEAR_JOINT = 0.1
"""Radius of "near the joint" in the attribution-under-attack figure, as a fraction of the image diagonal."""


def attribution_figure(model, clean: torch.Tensor, attacked: torch.Tensor, joint: str, path: Path) -> dict:
    """Saliency of ``joint`` on a clean and an attacked image, side by side (thesis: it moves onto the
    pattern). Returns, for both, the fraction of saliency mass inside the pattern's support (informative
    for a cut-out pattern; ~1 for a full-image one) and the fraction within ``NEAR_JOINT`` of the image
    diagonal of the joint's clean heat-map peak (the evidence leaving the person drops it)."""
    from ..attribution.explain import explain
    from ..attribution.targets import NoPeakError, PeakTarget

    heats, notes = [], []
    for img in (clean, attacked):
        try:
            heats.append(explain(model, img[None], PeakTarget(joint), "saliency").heat[0].detach())
            notes.append("")
        except NoPeakError:
            heats.append(torch.zeros(img.shape[-2:]))
            notes.append(" (no peak)")
    support = ((attacked - clean).abs().amax(0) > 0.5).float()
    frac = [float((h * support).sum() / h.sum().clamp_min(1e-12)) for h in heats]
    with torch.no_grad():
        maps = model(clean[None]).heatmaps[0, joint_index(joint)]
    row, col = divmod(int(maps.argmax()), maps.shape[-1])
    hh, ww = clean.shape[-2:]
    ys, xs = torch.meshgrid(torch.arange(hh), torch.arange(ww), indexing="ij")
    cy, cx = (row + 0.5) * hh / maps.shape[-2], (col + 0.5) * ww / maps.shape[-1]
    disc = (((ys - cy) ** 2 + (xs - cx) ** 2).sqrt() <= NEAR_JOINT * math.hypot(hh, ww)).float()
    near = [float((h * disc).sum() / h.sum().clamp_min(1e-12)) for h in heats]

    def draw(ax):
        import matplotlib.pyplot as plt

        ax.axis("off")
        fig = ax.figure
        fig.clf()
        for k, (img, h, title) in enumerate(zip((clean, attacked), heats, ("clean", "with pattern"),
                                                strict=True)):
            a = fig.add_subplot(1, 2, k + 1)
            a.imshow(img.permute(1, 2, 0).clamp(0, 255).byte().cpu().numpy())
            a.imshow(h.cpu().numpy(), cmap=plt.cm.magma, alpha=0.6)
            a.set_title(f"{joint} saliency, {title}{notes[k]}\nmass on pattern {frac[k]:.2f}, "
                        f"near the joint {near[k]:.2f}", fontsize=8)
            a.axis("off")
    _plot(path, draw)
    return {"joint": joint, "saliency_on_pattern_clean": frac[0], "saliency_on_pattern_attacked": frac[1],
            "saliency_near_joint_clean": near[0], "saliency_near_joint_attacked": near[1],
            "near_joint_radius_px": NEAR_JOINT * math.hypot(hh, ww), "no_peak": [bool(n) for n in notes]}


def rebuild_test_split(config: dict):
    """The test split of a universal attack run, rebuilt from its ``config.yaml`` as the run built it."""
    d = config["data"]
    _, test = build_datasets(images=_opt_path(d.get("images")), coco=_opt_path(d.get("coco")),
                             coco_images=_opt_path(d.get("coco_images")),
                             test_images=_opt_path(d.get("test_images")), size=tuple(d["size"]),
                             test_fraction=d["test_fraction"], seed=config["loop"]["seed"],
                             max_images=d.get("max_images"), rendered=_opt_path(d.get("rendered")),
                             clothing_mask=bool(d.get("clothing_mask")))
    return test


def evaluate_universal_command(run_dir: Path, *, out: Path | None, images: Path | None, sweep: bool,
                               mask: Path | None, explain_joint: str | None, model_name: str | None = None,
                               weights: Path | None = None) -> dict:
    """``invisible evaluate universal RUN``: re-evaluate a universal pattern on its test split (or on
    ``images``), with robustness sweeps, the pattern cut out by ``mask`` vs the full pattern, and the
    saliency of a joint with and without the pattern."""
    from ..attacks.noise_attacks import detect_joints
    from ..data.datasets import ImageFolder
    from ..models import load_model

    config, attack = load_universal_run(run_dir)
    d = config["data"]
    hw = tuple(d["size"])
    if images is not None:
        test = ImageFolder(images, hw)
    else:
        test = rebuild_test_split(config)
    model = load_model(model_name or config["model"], weights or _opt_path(config.get("weights")))
    target_people = None
    tpath = Path(run_dir) / "artifacts" / "target_pose.json"
    if tpath.is_file():
        target_people, _ = load_pose(tpath)
    eval_cfg = {"command": "evaluate universal", "run": str(run_dir), "images": images, "sweep": sweep,
                "mask": mask, "explain_joint": explain_joint, "test_count": len(test)}
    run = RunFolder(out or Path(run_dir) / "evaluate", eval_cfg)
    settings, radius, tr = config["decode_settings"], config["radius"], config["target_radius"]
    ev = evaluate_attack(model, attack, test, decode_settings=settings, radius=radius,
                         target_people=target_people, target_radius=tr)
    result: dict = {"full_pattern": ev.summary()}
    if mask is not None:
        m = load_mask(mask, hw)

        def cut(att, batch):
            return (batch["image"] + att.formation.applied().detach() * m).clamp(0, 255)

        cut_ev = evaluate_attack(model, attack, test, decode_settings=settings, radius=radius,
                                 target_people=target_people, target_radius=tr, images_fn=cut)
        result["masked_pattern"] = cut_ev.summary()
    if sweep:
        result["robustness"] = write_sweeps(run, model, attack, test, target_people, tr, settings, 8)
    if explain_joint is not None:
        s = test[0]
        adv = attack.apply(s["image"][None])[0]
        if not len(detect_joints(model, s["image"][None], settings)[0]):
            run.log("attribution: the first test image has no person; figure drawn anyway")
        result["attribution"] = attribution_figure(model, s["image"], adv, explain_joint,
                                                   run.figures / f"saliency_{explain_joint}.png")
    boxplot_figure(ev, run.figures / "metrics_boxplot.png", "universal pattern (test split)")
    run.write_csv("metrics.csv", ev.rows())
    run.write_json("metrics.json", {**result, "per_image": ev.rows()})
    run.log("done")
    return result


def _opt_path(value) -> Path | None:
    return Path(value) if value else None
