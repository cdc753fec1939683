"""``invisible evaluate transfer``: an attack run's evaluation images through a second, independent estimator.

The attack was made against a white-box network. Its stored evaluation images (clean and attacked, see
:mod:`invisible.experiments.eval_images`) are run through that network again and through another
estimator (BlazePose by default), and the same metrics (:mod:`invisible.metrics`: joint ratio, total
fail, distance ratio against the clean detection and against ground truth, PCK@alpha) are written side
by side into ``RUN/transfer/<estimator>/``, a run folder of its own::

    RUN/transfer/blazepose/
      config.yaml     estimators, their settings, radius, alpha
      metrics.json    {"estimators", "summary": {"white_box", "black_box"}, "side_by_side",
                       "seconds_per_image", "per_image"}
      metrics.csv     one row per image: white_box.<metric>, black_box.<metric>
      figures/transfer.png            mean of each metric, both estimators
      figures/examples_<name>.png     clean | attacked, white-box (top) and black-box (bottom) skeletons
      log.txt
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

import numpy as np
import torch
import yaml

from .._checks import InvisibleError
from ..attacks.noise_attacks import Evaluation
from ..data.images import save_image
from ..estimators import Estimator
from ..metrics import DEFAULT_RADIUS, SCALAR_FIELDS, evaluate_detections
from ..pose.settings import PRESETS
from ..runs import RunFolder
from ..viz.skeleton import draw_people
from .eval_images import EvalImages, eval_images_from_run

ROLES = ("white_box", "black_box")
"""The two columns of a transfer report: the attacked network and the estimator it is transferred to."""
EXAMPLE_FIGURES = 4
"""Example drawings written per report (the first images)."""
PLOTTED = ("joint_ratio", "total_fail", "distance_clean", "distance_gt", "pck_clean", "pck_attacked")


def evaluate_estimator(estimator: Estimator, clean: torch.Tensor, attacked: torch.Tensor,
                       ground_truth: Sequence[np.ndarray | None] | None = None,
                       radius: float = DEFAULT_RADIUS, alpha: float = 0.2,
                       batch_size: int = 8) -> tuple[Evaluation, float]:
    """Detect people with and without the attack and compute every metric per image.

    Args:
        estimator: any :class:`~invisible.estimators.Estimator`.
        clean, attacked: (N, 3, H, W) float RGB 0..255.
        ground_truth: per image (P, 18, 3) people (x, y, visibility; pixels) or None.
        radius: distance-metric radius in pixels. alpha: PCK threshold as a fraction of the torso.
    Returns:
        (the per-image :class:`~invisible.attacks.noise_attacks.Evaluation`, seconds per image, both
        versions of an image counted as two).
    """
    n = clean.shape[0]
    truth = list(ground_truth) if ground_truth is not None else [None] * n
    metrics, clean_all, adv_all = [], [], []
    start = time.perf_counter()
    for s in range(0, n, batch_size):
        c = estimator(clean[s:s + batch_size])
        a = estimator(attacked[s:s + batch_size])
        for ci, ai, gt in zip(c, a, truth[s:s + batch_size], strict=True):
            metrics.append(evaluate_detections(ci, ai, gt, radius, alpha))
        clean_all += c
        adv_all += a
    seconds = (time.perf_counter() - start) / max(2 * n, 1)
    return Evaluation(metrics, clean_all, adv_all), seconds


@dataclass
class TransferResult:
    """The white-box and black-box evaluations of the same stored images."""

    names: tuple[str, ...]
    estimators: dict[str, str]
    """Role (``white_box``, ``black_box``) -> estimator name."""
    evaluations: dict[str, Evaluation]
    seconds_per_image: dict[str, float]

    def side_by_side(self) -> dict[str, dict[str, float]]:
        """Metric -> {role: mean over images (NaN ignored)}."""
        summaries = {r: self.evaluations[r].summary() for r in ROLES}
        return {m: {r: summaries[r][m]["mean"] for r in ROLES} for m in SCALAR_FIELDS}

    def summary(self) -> dict:
        return {"estimators": self.estimators, "images": len(self.names),
                "summary": {r: self.evaluations[r].summary() for r in ROLES},
                "side_by_side": self.side_by_side(), "seconds_per_image": self.seconds_per_image}

    def rows(self) -> list[dict]:
        """One flat dict per image: ``image``, ``name``, then ``<role>.<metric>`` for both roles."""
        rows = []
        for i, name in enumerate(self.names):
            row: dict = {"image": i, "name": name}
            for r in ROLES:
                m = self.evaluations[r].metrics[i]
                row.update({f"{r}.{f}": getattr(m, f) for f in SCALAR_FIELDS})
            rows.append(row)
        return rows


def transfer(images: EvalImages, black_box: Estimator, white_box: Estimator, radius: float = DEFAULT_RADIUS,
             alpha: float = 0.2, batch_size: int = 8) -> TransferResult:
    """Evaluate stored images on the white-box and the black-box estimator (no files written)."""
    evals, secs = {}, {}
    for role, est in zip(ROLES, (white_box, black_box), strict=True):
        evals[role], secs[role] = evaluate_estimator(est, images.clean, images.attacked, images.ground_truth,
                                                     radius, alpha, batch_size)
    names = {"white_box": white_box.name, "black_box": black_box.name}
    return TransferResult(images.names, names, evals, secs)


def white_box_from_config(run_dir: str | Path) -> dict[str, str | None]:
    """The attacked network of a run from its ``config.yaml``: ``model`` (default ``mobilenet_thin``),
    ``weights`` and the decoding preset (``decode_settings`` or ``settings``, default ``tf_pose``)."""
    path = Path(run_dir) / "config.yaml"
    cfg = {}
    if path.is_file():
        try:
            cfg = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as exc:
            raise InvisibleError(f"{path}: not YAML ({exc})") from None
    preset = next((cfg[k] for k in ("decode_settings", "settings") if isinstance(cfg.get(k), str)
                   and cfg[k] in PRESETS), "tf_pose")
    model = cfg.get("model") if isinstance(cfg.get("model"), str) else "mobilenet_thin"
    weights = cfg.get("weights") if isinstance(cfg.get("weights"), str) else None
    return {"model": model, "weights": weights, "decode_settings": preset}


def run_transfer(run_dir: str | Path, black_box: Estimator, white_box: Estimator, config: dict,
                 radius: float = DEFAULT_RADIUS, alpha: float = 0.2, batch_size: int = 8) -> dict:
    """Write the transfer report of an attack run into ``RUN/transfer/<black_box.name>/``.

    Args:
        run_dir: an attack run folder holding ``artifacts/eval_images/``, or a 2D noise run (see
            :func:`~invisible.experiments.eval_images.eval_images_from_run`).
        black_box, white_box: the estimator to transfer to and the attacked network (as an estimator).
        config: the resolved command configuration (written to the report's ``config.yaml``).
    Returns:
        The ``metrics.json`` content.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InvisibleError(f"{run_dir}: no such run folder")
    images = eval_images_from_run(run_dir)
    report = RunFolder(run_dir / "transfer" / black_box.name, config)
    report.log(f"{len(images.names)} images; white box {white_box.name}, black box {black_box.name}")
    result = transfer(images, black_box, white_box, radius, alpha, batch_size)
    summary = {**result.summary(), "radius": radius, "alpha": alpha, "per_image": result.rows()}
    report.write_json("metrics.json", summary)
    report.write_csv("metrics.csv", result.rows())
    metric_figure(result, report.figures / "transfer.png")
    for i in range(min(EXAMPLE_FIGURES, len(images.names))):
        name = images.names[i]
        save_image(example_figure(images, result, i), report.figures / f"examples_{name}.png")
    sbs = result.side_by_side()
    fails = ", ".join(f"{result.estimators[r]} {sbs['total_fail'][r]:.3f}" for r in ROLES)
    report.log(f"done: mean total-fail {fails}")
    return summary


def transfer_command(run_dir: str | Path, *, estimator: str = "blazepose", model: str | None = None,
                     weights: str | Path | None = None, decode_settings: str | None = None,
                     radius: float = DEFAULT_RADIUS, alpha: float = 0.2) -> dict:
    """``invisible evaluate transfer RUN --estimator NAME``: build both estimators and run
    :func:`run_transfer`. The white-box network and decoding preset default to the run's own
    (:func:`white_box_from_config`); ``estimator`` is any name of :data:`invisible.estimators.ESTIMATORS`."""
    from ..estimators import load_estimator

    if not Path(run_dir).is_dir():
        raise InvisibleError(f"{run_dir}: no such run folder")
    wb = white_box_from_config(run_dir)
    model = model or wb["model"]
    weights = weights or wb["weights"]
    preset = decode_settings or wb["decode_settings"]
    black = load_estimator(estimator)
    white = load_estimator(model, weights=weights, settings=preset)
    config = {"command": "evaluate transfer", "estimator": estimator_config(black),
              "white_box": {"model": model, "weights": str(weights) if weights else None,
                            "decode_settings": preset},
              "radius": radius, "alpha": alpha}
    try:
        return run_transfer(run_dir, black, white, config, radius, alpha)
    finally:
        black.close()


def example_figure(images: EvalImages, result: TransferResult, i: int) -> torch.Tensor:
    """(3, 2H, 2W) drawing of image ``i``: clean | attacked; white-box people on top, black-box below."""
    rows = []
    for r in ROLES:
        ev = result.evaluations[r]
        rows.append(torch.cat([draw_people(images.clean[i], ev.clean_people[i]),
                               draw_people(images.attacked[i], ev.attacked_people[i])], dim=-1))
    return torch.cat(rows, dim=-2)


def metric_figure(result: TransferResult, path: Path) -> None:
    """Grouped bars: the mean of each metric (NaN-free ones) for both estimators."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sbs = result.side_by_side()
    names = [m for m in PLOTTED if all(math.isfinite(sbs[m][r]) for r in ROLES)]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, r in enumerate(ROLES):
        ax.bar(x + (k - 0.5) * 0.4, [sbs[m][r] for m in names], width=0.4,
               label=f"{result.estimators[r]} ({r.replace('_', '-')})")
    ax.set_xticks(x, names, rotation=20)
    ax.set_ylabel("mean over images")
    ax.set_title(f"transfer of the attack, {len(result.names)} images")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    tmp.replace(path)


def estimator_config(estimator: Estimator) -> dict:
    """The settings of an estimator as plain values (for a run's config)."""
    settings = getattr(estimator, "settings", None)
    out: dict = {"name": estimator.name}
    if is_dataclass(settings):
        out["settings"] = asdict(settings)
    size = getattr(estimator, "size", None)
    if size is not None:
        out["size"] = list(size)
    return out


__all__ = ["EXAMPLE_FIGURES", "ROLES", "TransferResult", "estimator_config", "evaluate_estimator",
           "example_figure", "metric_figure", "run_transfer", "transfer", "transfer_command",
           "white_box_from_config"]
