"""The evaluation images of an attack run, stored so that any estimator can re-run them later (transfer).

An attack run evaluates its attack on held-out images; white-box metrics are computed on them at once.
To measure the same attack on another estimator afterwards, without re-creating the data split or the
image formation (noise, poster, T-shirt), the run stores the images themselves::

    RUN/artifacts/eval_images/
      index.json           {"names": [...], "size": [H, W], "ground_truth": [per image: people or null]}
      clean/NAME.png       the image without the attack (8-bit RGB)
      attacked/NAME.png    the same image with the attack (8-bit RGB)

Ground truth, when known, is per image a list of people, each 18 rows ``[x, y, visibility]`` in
:data:`~invisible.pose.skeleton.JOINTS` order (input pixels of the stored image; null where missing).

Images are 8-bit PNG: both estimators see exactly the same pixels, as they would after saving or
printing; the white-box numbers of the transfer report are recomputed on them (they can differ slightly
from the attack run's float numbers). The 2D noise runs (``invisible attack single|masked|universal|
invisible``) need not store them: :func:`eval_images_from_run` rebuilds their images from the run's
config and perturbation.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError, ShapeError, check_images
from ..data.images import load_image, save_image
from ..pose.skeleton import NUM_JOINTS
from ..runs import RunFolder, atomic_write_text

EVAL_IMAGES = Path("artifacts") / "eval_images"
"""Where a run keeps its evaluation images, relative to the run folder."""


class EvalImagesError(InvisibleError, ValueError):
    """A run folder holds no (or inconsistent) stored evaluation images."""


@dataclass(frozen=True)
class EvalImages:
    """The stored evaluation images of a run.

    Attributes:
        clean, attacked: (N, 3, H, W) float RGB 0..255 (integer values).
        names: N image names (file stems).
        ground_truth: per image a (P, 18, 3) float64 array (x, y, visibility; NaN where missing) or None.
    """

    clean: torch.Tensor
    attacked: torch.Tensor
    names: tuple[str, ...]
    ground_truth: tuple[np.ndarray | None, ...]


def save_eval_images(run: RunFolder | str | Path, clean: torch.Tensor, attacked: torch.Tensor,
                     ground_truth: Sequence[np.ndarray | None] | None = None,
                     names: Sequence[str] | None = None) -> Path:
    """Store an attack run's evaluation images (see the module docstring for the layout).

    Args:
        run: the attack's :class:`RunFolder` or its path.
        clean, attacked: (N, 3, H, W) float RGB 0..255, same shape (rounded to 8 bits when written).
        ground_truth: per image (P, 18, 3) people (x, y, visibility in the images' pixels) or None.
        names: file stems, default ``0000``, ``0001``, ...
    Returns:
        The ``eval_images`` folder. Calling it again with the same names overwrites (each file atomically).
    """
    root = Path(run.root if isinstance(run, RunFolder) else run) / EVAL_IMAGES
    check_images(clean, "clean")
    check_images(attacked, "attacked")
    if clean.shape != attacked.shape:
        raise ShapeError(f"clean {tuple(clean.shape)} and attacked {tuple(attacked.shape)} images "
                         "differ in shape")
    n = clean.shape[0]
    names = [f"{i:04d}" for i in range(n)] if names is None else [str(s) for s in names]
    if len(names) != n or len(set(names)) != n:
        raise ShapeError(f"names: expected {n} distinct names, got {len(names)} ({len(set(names))} distinct)")
    if ground_truth is not None and len(ground_truth) != n:
        raise ShapeError(f"ground_truth: {len(ground_truth)} entries for {n} images")
    truth = [None if g is None else _people_list(g) for g in (ground_truth or [None] * n)]
    for name, c, a in zip(names, clean, attacked, strict=True):
        save_image(c, root / "clean" / f"{name}.png")
        save_image(a, root / "attacked" / f"{name}.png")
    index = {"names": names, "size": list(clean.shape[-2:]), "ground_truth": truth}
    atomic_write_text(root / "index.json", json.dumps(index) + "\n")
    return root


def apply_noise(attack, dataset, batch_size: int = 8) -> EvalImages:
    """Apply a :class:`~invisible.attacks.noise_attacks.NoiseAttack` to every sample of ``dataset`` (dict
    samples: ``"image"``, optional ``"mask"``, ``"index"``, ``"joints"``); images rounded to 8-bit values."""
    clean, adv, truth = [], [], []
    device = attack.formation.delta.device
    per_image = attack.formation.count > 1
    for start in range(0, len(dataset), batch_size):
        samples = [dataset[i] for i in range(start, min(start + batch_size, len(dataset)))]
        images = torch.stack([s["image"] for s in samples]).to(device)
        masks = torch.stack([s["mask"] for s in samples]).to(device) if "mask" in samples[0] else None
        index = torch.tensor([s["index"] for s in samples], device=device) if per_image else None
        clean.append(images.cpu())
        adv.append(attack.apply(images, masks, index).cpu())
        truth += [s.get("joints") for s in samples]
    names = tuple(f"{i:04d}" for i in range(len(truth)))
    return EvalImages(_quantise(torch.cat(clean)), _quantise(torch.cat(adv)), names, tuple(truth))


@torch.no_grad()
def save_formation_eval_images(run: RunFolder | str | Path, formation, dataset, clean_of, truth_of=None,
                               limit: int = 64, batch_size: int = 4) -> int:
    """Store the first ``limit`` samples of ``dataset`` as an image formation (a poster, a garment texture)
    renders them: ``clean_of(formation, batch)`` without the attack, ``formation(batch)`` with it, and
    ``truth_of(sample)`` ((P, 18, 3) or None) as ground truth; names are the samples' ``"sample"`` ids.
    The formation is evaluated in eval mode (no EOT). Returns the number stored."""
    from ..attacks.loop import collate

    was = formation.training
    formation.eval()
    clean, attacked, truth, names = [], [], [], []
    subset = [dataset[i] for i in range(min(limit, len(dataset)))]
    try:
        for start in range(0, len(subset), batch_size):
            samples = subset[start:start + batch_size]
            batch = collate(samples)
            clean.append(clean_of(formation, batch).cpu())
            attacked.append(formation(batch).cpu())
            truth += [truth_of(s) if truth_of else None for s in samples]
            names += [f"{s['sample']:05d}" for s in samples]
    finally:
        formation.train(was)
    if subset:
        save_eval_images(run, torch.cat(clean), torch.cat(attacked), truth if truth_of else None, names)
    return len(subset)


def save_noise_eval_images(run: RunFolder | str | Path, attack, dataset, batch_size: int = 8) -> Path:
    """:func:`apply_noise` then :func:`save_eval_images`: one call for a noise attack run to store its
    evaluation images."""
    ev = apply_noise(attack, dataset, batch_size)
    has_truth = any(t is not None for t in ev.ground_truth)
    return save_eval_images(run, ev.clean, ev.attacked, ev.ground_truth if has_truth else None, ev.names)


def eval_images_from_run(run_dir: str | Path) -> EvalImages:
    """The evaluation images of any attack run: the stored ones (:func:`load_eval_images`) or, for the 2D
    noise runs that predate them, rebuilt from the run's ``config.yaml`` and ``artifacts/delta.npy``:

    - ``attack universal|invisible``: the test split rebuilt as the run built it, plus the pattern;
    - ``attack single|masked``: the run's image files resized to its size, plus each image's perturbation.

    Raises:
        EvalImagesError: neither stored images nor a noise run to rebuild them from.
    """
    run_dir = Path(run_dir)
    if (run_dir / EVAL_IMAGES / "index.json").is_file():
        return load_eval_images(run_dir)
    cfg_path = run_dir / "config.yaml"
    command = None
    if cfg_path.is_file():
        import yaml

        command = (yaml.safe_load(cfg_path.read_text()) or {}).get("command")
    if command in ("attack universal", "attack invisible"):
        return _universal_images(run_dir)
    if command in ("attack single", "attack masked"):
        return _single_images(run_dir)
    raise EvalImagesError(f"{run_dir}: no {EVAL_IMAGES}/index.json and not a 2D noise attack run "
                          f"(command {command!r}); the attack run must store its evaluation images "
                          "(invisible.experiments.eval_images.save_eval_images)")


def _universal_images(run_dir: Path) -> EvalImages:
    from .noise_runs import load_universal_run, rebuild_test_split

    config, attack = load_universal_run(run_dir)
    return apply_noise(attack, rebuild_test_split(config))


def _single_images(run_dir: Path) -> EvalImages:
    import yaml

    from ..data.images import resize

    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    delta_path = run_dir / "artifacts" / "delta.npy"
    if not delta_path.is_file():
        raise EvalImagesError(f"{run_dir}: no artifacts/delta.npy; the attack run did not finish")
    delta = torch.from_numpy(np.load(delta_path)).float()
    paths = [Path(p) for p in config["images"]]
    if delta.shape[0] != len(paths):
        raise EvalImagesError(f"{delta_path}: {delta.shape[0]} perturbations for {len(paths)} images")
    size = tuple(config["size"])
    clean = torch.stack([resize(load_image(p), size) for p in paths])
    if tuple(delta.shape[1:]) != tuple(clean.shape[1:]):
        raise EvalImagesError(f"{delta_path}: perturbation {tuple(delta.shape[1:])} does not fit images "
                              f"{tuple(clean.shape[1:])}")
    names = tuple(f"{i:02d}_{p.stem}" for i, p in enumerate(paths))
    return EvalImages(_quantise(clean), _quantise(clean + delta), names, (None,) * len(paths))


def _quantise(images: torch.Tensor) -> torch.Tensor:
    """Round to the 8-bit values a saved image holds (0..255 integers, as float)."""
    return images.clamp(0, 255).round()


def load_eval_images(run_dir: str | Path) -> EvalImages:
    """Read the evaluation images a run stored with :func:`save_eval_images`.

    Raises:
        EvalImagesError: the run has no ``artifacts/eval_images/`` or it is incomplete.
    """
    root = Path(run_dir) / EVAL_IMAGES
    index_path = root / "index.json"
    if not index_path.is_file():
        raise EvalImagesError(f"{run_dir}: no {EVAL_IMAGES}/index.json; the attack run must store its "
                              "evaluation images (invisible.experiments.eval_images.save_eval_images)")
    try:
        index = json.loads(index_path.read_text())
        names = tuple(str(s) for s in index["names"])
        truth_in = index.get("ground_truth") or [None] * len(names)
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise EvalImagesError(f"{index_path}: not an eval_images index ({exc})") from None
    if not names:
        raise EvalImagesError(f"{index_path}: lists no images")
    if len(truth_in) != len(names):
        raise EvalImagesError(f"{index_path}: {len(truth_in)} ground-truth entries for {len(names)} images")
    clean, attacked = [], []
    for name in names:
        for kind, out in (("clean", clean), ("attacked", attacked)):
            path = root / kind / f"{name}.png"
            if not path.is_file():
                raise EvalImagesError(f"{path}: missing (listed in {index_path})")
            out.append(load_image(path))
    if len({tuple(c.shape) for c in clean + attacked}) != 1:
        raise EvalImagesError(f"{root}: the stored images differ in size")
    truth = tuple(None if t is None else _people_array(t, index_path) for t in truth_in)
    return EvalImages(torch.stack(clean), torch.stack(attacked), names, truth)


def _people_list(people: np.ndarray) -> list:
    arr = np.asarray(people, dtype=np.float64)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3 or arr.shape[1:] != (NUM_JOINTS, 3):
        raise ShapeError(f"ground truth: expected (P, {NUM_JOINTS}, 3) x, y, visibility, got {arr.shape}")
    return [[[None if not np.isfinite(v) else float(v) for v in row] for row in p] for p in arr]


def _people_array(people: list, where: Path) -> np.ndarray:
    try:
        arr = np.array([[[np.nan if v is None else float(v) for v in row] for row in p] for p in people],
                       dtype=np.float64).reshape(len(people), NUM_JOINTS, 3)
    except (TypeError, ValueError) as exc:
        raise EvalImagesError(f"{where}: ground truth is not (P, {NUM_JOINTS}, 3) per image "
                              f"({exc})") from None
    return arr


__all__ = ["EVAL_IMAGES", "EvalImages", "EvalImagesError", "apply_noise", "eval_images_from_run",
           "load_eval_images", "save_eval_images", "save_formation_eval_images", "save_noise_eval_images"]
