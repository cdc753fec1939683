"""Run folders of the poster attack (``invisible attack poster``) and the 16-run study with its report
(``invisible attack poster-study``).

One run trains a poster texture on a dataset's train split (:class:`~invisible.attacks.poster.PosterTexture`
+ a suppression loss + the shared loop) and evaluates it on the test split. It writes:
    - ``artifacts/texture.npy`` ((3, Ht, Wt) float32, 0..255) and ``artifacts/texture.png``;
    - ``figures/before_after_*.png`` (blank poster | attacked, skeletons drawn), ``figures/loss.png``,
      ``figures/metrics_boxplot.png``;
    - ``metrics.json``: the attack's report (loss reached, seconds per step, images/s), the test summary,
      a control (the same test images with a uniform-noise texture, seeded, to separate the optimised
      texture from "something is pasted there"), and per-image metrics with the per-joint survivors;
      ``metrics.csv``, ``history.csv``; ``checkpoints/last.pt`` (rerunning resumes).

The "clean" reference of every metric is the render with the blank poster, so the joint ratio says how much
of the pose the texture removes beyond what the poster itself hides.

The study runs the 16 setups (4 datasets x 2 interpolations x 2 losses) in one folder each, sequentially or
as Ray tasks, then :func:`study_report` writes the figures of thesis figures 4.28-4.31 and a table.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from .._checks import InvisibleError, check_choice
from ..attacks.loop import LoopSettings, collate, optimise
from ..attacks.noise_attacks import Evaluation, detect_people
from ..attacks.poster import INTERPOLATIONS, POSTER_LOSSES, EOTSettings, PosterTexture, poster_loss
from ..data.images import save_image
from ..data.poster_scenes import VARIANTS, PosterCrops, PosterScenes
from ..metrics import evaluate_detections
from ..pose.skeleton import JOINTS
from ..runs import RunFolder, atomic_write_text
from ..viz.skeleton import draw_people
from .noise_runs import boxplot_figure, loss_figure

FIGURES_PER_RUN = 4
_CLEAN_CACHE: dict = {}
SETUP_FIELDS = ("variant", "interp", "loss")


def evaluate_poster(
    model,
    formation: PosterTexture,
    dataset,
    *,
    batch_size: int = 4,
    decode_settings: str = "tf_pose",
    radius: float = 30.0,
    control_seed: int | None = 0,
) -> tuple[Evaluation, Evaluation | None]:
    """Decode every sample with the blank poster (clean) and with the texture pasted (attacked).

    Returns the evaluation of the texture and, unless ``control_seed`` is None, of a uniform-noise texture
    of the same size (seeded) on the same images. The clean detections of a :class:`PosterScenes` split are
    computed once per process and network (the study's four setups of a dataset share them).
    """
    was_training = formation.training
    formation.eval()
    control = None
    if control_seed is not None:
        g = torch.Generator().manual_seed(int(control_seed))
        control = PosterTexture(tuple(formation.texture.shape[-2:]), formation.mode, "uniform", generator=g)
        control = control.to(formation.texture.device).eval()
    out = {"attack": ([], [], []), "control": ([], [], [])}
    device = formation.texture.device
    try:
        for start in range(0, len(dataset), batch_size):
            samples = [dataset[i] for i in range(start, min(start + batch_size, len(dataset)))]
            batch = {
                k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in collate(samples).items()
            }
            if isinstance(dataset, PosterScenes):
                key = (
                    id(model),
                    str(dataset.root),
                    decode_settings,
                    tuple(dataset.ids[start : start + len(samples)]),
                )
                if key not in _CLEAN_CACHE:
                    _CLEAN_CACHE[key] = detect_people(model, batch["image"], decode_settings)
                clean = _CLEAN_CACHE[key]
            else:
                clean = detect_people(model, batch["image"], decode_settings)
            with torch.no_grad():
                runs = {"attack": formation(batch)}
                if control is not None:
                    runs["control"] = control(batch)
            for name, images in runs.items():
                attacked = detect_people(model, images, decode_settings)
                metrics, cl, at = out[name]
                for c, a in zip(clean, attacked, strict=True):
                    metrics.append(evaluate_detections(c, a, None, radius))
                cl += clean
                at += attacked
    finally:
        formation.train(was_training)
    attack = Evaluation(*out["attack"])
    return attack, (Evaluation(*out["control"]) if control is not None else None)


def store_poster_eval_images(run: RunFolder, formation: PosterTexture, dataset, limit: int = 64) -> int:
    """Store the first ``limit`` test scenes with the blank poster (clean) and with the texture pasted
    (attacked) in ``RUN/artifacts/eval_images`` (:mod:`invisible.experiments.eval_images`), so
    ``invisible evaluate transfer RUN`` measures the poster on another estimator. Returns the count."""
    from .eval_images import save_formation_eval_images

    return save_formation_eval_images(run, formation, dataset, lambda f, b: b["image"], limit=limit)


def _texture_image(formation: PosterTexture) -> torch.Tensor:
    return formation.texture.detach()[0].clamp(0, 255).cpu()


_ADDED_KEYS = {"margin": 0.0, "texture_size": None, "lr_schedule": "constant",
               "eot_geometry": {"shift": 0.0, "scale": 0.0, "rotation": 0.0}}
"""Config keys newer than the first poster runs, with what a run folder that lacks one meant by it."""


def run_poster_attack(
    model,
    dataset_dir: str | Path,
    out: str | Path,
    *,
    interp: str = "bilinear",
    loss: str = "heat_paf",
    margin: float = 0.0,
    steps: int = 200,
    batch_size: int = 4,
    lr: float = 2.0,
    lr_schedule: str = "constant",
    texture_init: str = "grey",
    eot: EOTSettings | None = None,
    seed: int = 0,
    checkpoint_every: int = 25,
    decode_settings: str = "tf_pose",
    radius: float = 30.0,
    progress: bool = True,
    max_train: int | None = None,
    train_crop: tuple[int, int] | None = None,
    texture_size: tuple[int, int] | None = None,
    stop_after: int | None = None,
) -> dict:
    """Train a poster texture on ``dataset_dir``'s train split, evaluate on its test split; write ``out``.

    Args:
        interp: ``bilinear`` or ``nearest``; loss: ``heat_paf`` or ``paf`` (:data:`POSTER_LOSSES`).
        margin: hinge of the loss in map units (:func:`~invisible.attacks.poster.poster_loss`; 0 = the
            thesis's L2). Map values within +-margin of 0 cost nothing, so the steps go to the scenes and
            cells where a detection still survives.
        steps, batch_size, lr: Adam steps, samples per step, learning rate in 0..255 texture units.
        lr_schedule: ``constant`` or ``cosine`` (from ``lr`` down to 0 at ``steps``; see
            :class:`~invisible.attacks.loop.LoopSettings`).
        texture_init: ``grey`` or ``uniform`` (seeded by ``seed``).
        max_train: use only the first this many training samples (quick runs).
        train_crop: train on (h, w) windows around the posters (:class:`PosterCrops`, a speed-up; the test
            split is always evaluated on full images).
        texture_size: (h, w) texels of the optimised texture; None = the dataset's (128 x 128). The
            homographies are rescaled (:class:`PosterTexture`). Run folders from before a key existed
            resume at its old meaning (:data:`_ADDED_KEYS`).
        stop_after: stop the loop after this step (a checkpoint is written; for tests of resume).
    Returns:
        the ``metrics.json`` content (without the per-image rows). A run folder that already finished
        ``steps`` steps is not redone: its stored result is returned.
    """
    check_choice(interp, INTERPOLATIONS, "interpolation")
    settings = LoopSettings(  # validated before the run folder exists
        steps=steps,
        batch_size=batch_size,
        optimizer="adam",
        lr=lr,
        lr_schedule=lr_schedule,
        checkpoint_every=checkpoint_every,
        progress=progress,
        seed=seed,
    )
    loss_fn = poster_loss(loss, margin)
    eot = eot or EOTSettings()
    config = {
        "command": "attack poster",
        "dataset": str(Path(dataset_dir).resolve()),
        "interp": interp,
        "loss": loss,
        "margin": float(margin),
        "steps": steps,
        "batch_size": batch_size,
        "optimizer": "adam",
        "lr": lr,
        "lr_schedule": lr_schedule,
        "texture_init": texture_init,
        "eot": {"brightness": eot.brightness, "contrast": eot.contrast, "noise": eot.noise},
        "eot_geometry": {"shift": eot.shift, "scale": eot.scale, "rotation": eot.rotation},
        "seed": seed,
        "decode_settings": decode_settings,
        "radius": radius,
        "max_train": max_train,
        "train_crop": list(train_crop) if train_crop else None,
        "texture_size": [int(v) for v in texture_size] if texture_size is not None else None,
    }
    train = PosterScenes(dataset_dir, "train")  # before the run folder: a wrong path leaves no folder behind
    test = PosterScenes(dataset_dir, "test")
    run = RunFolder(out, config, resume_ignore=("steps",), added_keys=_ADDED_KEYS)
    done = run.root / "metrics.json"
    if done.is_file() and stop_after is None:
        previous = json.loads(done.read_text())
        if previous.get("attack", {}).get("steps") == steps:  # finished with these settings: nothing to redo
            previous.pop("per_image", None)
            return previous
    texture_size = tuple(texture_size) if texture_size is not None else train.texture_size
    if max_train is not None:
        from ..data.datasets import Subset

        train = Subset(train, range(min(max_train, len(train))))
    if train_crop:
        train = PosterCrops(train, train_crop)
    g = torch.Generator().manual_seed(seed)
    formation = PosterTexture(texture_size, interp, texture_init, eot, generator=g)
    device = next(model.parameters()).device if any(True for _ in model.parameters()) else torch.device("cpu")
    formation = formation.to(device).train()
    result = optimise(
        model,
        formation,
        loss_fn,
        train,
        settings,
        checkpoint_dir=run.checkpoints,
        log=run.log,
        stop_after=stop_after,
    )
    texture = _texture_image(formation)
    run.save_npy("texture.npy", texture.numpy().astype(np.float32))
    save_image(texture, run.artifacts / "texture.png")
    if stop_after is not None and result.steps < steps:
        run.log(f"stopped after step {result.steps} of {steps}")
        return {"attack": {"steps": result.steps}, "stopped": True}
    evaluation, control = evaluate_poster(
        model, formation, test, decode_settings=decode_settings, radius=radius, control_seed=seed + 1
    )
    _figures(run, model, formation, test, evaluation, result.history, f"poster {interp}/{loss}")
    step_seconds = [r["seconds"] for r in result.history[result.resumed_from :]]
    rows = []
    for i, m in enumerate(evaluation.metrics):
        d = m.as_dict()
        d.update({f"joint_{k}": v for k, v in d.pop("per_joint_attacked").items()})
        rows.append(
            {
                "test_sample": test.ids[i],
                **d,
                "control_joint_ratio": control.metrics[i].joint_ratio if control else math.nan,
            }
        )
    summary = {
        "setup": {"dataset": config["dataset"], "variant": test.variant, "interp": interp, "loss": loss},
        "attack": {
            "steps": result.steps,
            "loss": result.loss,
            "first_loss": result.history[0]["loss"] if result.history else None,
            "seconds": result.seconds,
            "seconds_per_step": float(np.mean(step_seconds)) if step_seconds else math.nan,
            "images_per_second": result.images_per_second,
            "resumed_from": result.resumed_from,
            "train_images": len(train),
            "test_images": len(test),
        },
        "summary": evaluation.summary(),
        # every test scene whose blank-poster render shows joints loses all of them (and there is one)
        "all_suppressed": bool(
            any(m.joints_clean for m in evaluation.metrics)
            and all(m.joints_attacked == 0 for m in evaluation.metrics if m.joints_clean)
        ),
        "test_images_with_clean_joints": int(sum(1 for m in evaluation.metrics if m.joints_clean)),
        "per_joint_survivors": dict(
            zip(
                JOINTS,
                np.sum([m.per_joint_attacked for m in evaluation.metrics], 0).astype(int).tolist(),
                strict=True,
            )
        )
        if evaluation.metrics
        else {},
        "control": control.summary() if control else None,
        "eval_images": store_poster_eval_images(run, formation, test),
    }
    run.write_csv("metrics.csv", rows)
    run.write_csv("history.csv", result.history)
    run.write_json("metrics.json", {**summary, "per_image": rows})
    s = summary["summary"]
    run.log(
        f"done: loss {result.loss:.6g}, joint ratio {s['joint_ratio']['mean']:.3f}, "
        f"total-fail {s['total_fail']['mean']:.3f}"
    )
    return summary


def _figures(
    run: RunFolder, model, formation: PosterTexture, test, evaluation: Evaluation, history, title: str
) -> None:
    for i in range(min(FIGURES_PER_RUN, len(test))):
        s = collate([test[i]])
        with torch.no_grad():
            adv = formation.eval()(
                {
                    k: v.to(formation.texture.device) if isinstance(v, torch.Tensor) else v
                    for k, v in s.items()
                }
            )[0].cpu()
        fig = torch.cat(
            [
                draw_people(s["image"][0], evaluation.clean_people[i]),
                draw_people(adv, evaluation.attacked_people[i]),
            ],
            dim=-1,
        )
        save_image(fig, run.figures / f"before_after_{test.ids[i]:05d}.png")
    loss_figure(history, run.figures / "loss.png")
    boxplot_figure(evaluation, run.figures / "metrics_boxplot.png", title)


# --- the study -------------------------------------------------------------------------------------------


def study_setups(variants: Sequence[str] = tuple(VARIANTS)) -> list[dict[str, str]]:
    """The study's setups: every variant x interpolation x loss (16 for the four variants)."""
    return [
        {"variant": v, "interp": i, "loss": lo}
        for v in variants
        for i in INTERPOLATIONS
        for lo in POSTER_LOSSES
    ]


def setup_name(setup: dict[str, str]) -> str:
    return f"{setup['variant']}-{setup['interp']}-{setup['loss']}"


def _find_datasets(datasets: str | Path, variants: Sequence[str]) -> dict[str, Path]:
    root = Path(datasets)
    found = {v: root / v for v in variants}
    missing = [v for v, p in found.items() if not (p / "split.json").is_file()]
    if missing:
        raise InvisibleError(
            f"{root}: expected one poster dataset per variant as {root}/VARIANT; missing "
            f"{', '.join(missing)} (make each with 'invisible dataset poster --variant V "
            f"--out {root}/V')"
        )
    return found


def _run_one(model_name: str, dataset: str, out: str, kwargs: dict) -> dict:
    """A study run in its own process (a Ray task): loads the network there."""
    from ..models import load_model

    return run_poster_attack(load_model(model_name), dataset, out, **kwargs)


def run_poster_study(
    model,
    datasets: str | Path,
    out: str | Path,
    *,
    variants: Sequence[str] = tuple(VARIANTS),
    ray: str | None = None,
    model_name: str = "mobilenet_thin",
    log: Callable[[str], None] | None = None,
    **kwargs,
) -> dict:
    """Run every setup of :func:`study_setups` into ``out/SETUP`` (each resumable), then the report.

    Args:
        datasets: a folder with one poster dataset per variant, ``datasets/VARIANT``.
        ray: None runs the setups one after another in this process; ``"auto"`` (a local cluster) or a
            cluster address runs each as a Ray task (:mod:`invisible.sweeps`; the network is
            loaded in the worker by ``model_name``; ``out`` and ``datasets`` must be on a file system every
            node sees).
        kwargs: passed to :func:`run_poster_attack` (steps, batch_size, lr, seed, ...).
    """
    for v in variants:
        check_choice(v, tuple(VARIANTS), "poster dataset variant")
    found = _find_datasets(datasets, variants)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    setups = study_setups(variants)
    t0 = time.perf_counter()
    if ray is None:
        for k, s in enumerate(setups):
            if log:
                log(f"[{k + 1}/{len(setups)}] {setup_name(s)}")
            run_poster_attack(
                model, found[s["variant"]], out / setup_name(s), interp=s["interp"], loss=s["loss"], **kwargs
            )
    else:
        from ..sweeps import run_jobs

        kw = {k: v for k, v in kwargs.items() if k != "progress"}
        jobs = [
            {
                "model_name": model_name,
                "dataset": str(found[s["variant"]].resolve()),
                "out": str((out / setup_name(s)).resolve()),
                "kwargs": {**kw, "interp": s["interp"], "loss": s["loss"], "progress": False},
            }
            for s in setups
        ]
        run_jobs(_run_one, jobs, ray=ray, names=[setup_name(s) for s in setups], log=log,
                 purpose="Running the poster study on a Ray cluster")
    report = study_report(out, setups)
    report["seconds"] = time.perf_counter() - t0
    return report


def _load_runs(out: Path, setups: Sequence[dict[str, str]]) -> list[tuple[dict[str, str], dict]]:
    runs = []
    for s in setups:
        path = out / setup_name(s) / "metrics.json"
        if not path.is_file():
            raise InvisibleError(
                f"{path.parent}: the run has not finished (no metrics.json); rerun the study"
            )
        runs.append((s, json.loads(path.read_text())))
    return runs


def study_report(out: str | Path, setups: Sequence[dict[str, str]] | None = None) -> dict:
    """The study's report from finished run folders ``out/SETUP``: figures and a table.

    Writes ``out/report/``: ``boxplots.png`` (joint ratio per setup, thesis figure 4.28), ``survivors.png``
    (which joints survive, per setup, figure 4.29), ``textures.png`` (figures 4.30-4.31), ``table.md`` and
    ``table.csv`` (mean/median of the joint ratio and total fail per setup), ``report.json``.
    """
    out = Path(out)
    setups = list(setups) if setups is not None else study_setups()
    runs = _load_runs(out, setups)
    rdir = out / "report"
    rdir.mkdir(parents=True, exist_ok=True)
    rows = []
    for s, m in runs:
        jr, tf = m["summary"]["joint_ratio"], m["summary"]["total_fail"]
        ctrl = (m.get("control") or {}).get("joint_ratio", {})
        graded = [r for r in m["per_image"] if r["joints_clean"]]  # scenes whose blank render shows joints
        rows.append(
            {
                "setup": setup_name(s),
                **s,
                "joint_ratio_mean": jr["mean"],
                "joint_ratio_median": jr["median"],
                "total_fail_mean": tf["mean"],
                "all_suppressed": bool(graded) and all(r["joints_attacked"] == 0 for r in graded),
                "hidden_scenes": int(sum(r["joints_attacked"] == 0 for r in graded)),
                "graded_scenes": len(graded),
                "attacked_joints_total": int(sum(r["joints_attacked"] for r in m["per_image"])),
                "control_joint_ratio_mean": ctrl.get("mean"),
                "test_images": m["attack"]["test_images"],
                "steps": m["attack"]["steps"],
                "seconds_per_step": m["attack"]["seconds_per_step"],
            }
        )
    _study_figures(out, rdir, runs)
    _write_csv(rdir / "table.csv", rows)
    lines = [
        "| setup | joint ratio mean | median | total fail mean | scenes with every joint gone | "
        "all joints suppressed | control ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ctrl = r["control_joint_ratio_mean"]
        lines.append(
            f"| {r['setup']} | {_f(r['joint_ratio_mean'])} | {_f(r['joint_ratio_median'])} | "
            f"{_f(r['total_fail_mean'])} | {r['hidden_scenes']} / {r['graded_scenes']} | "
            f"{'yes' if r['all_suppressed'] else 'no'} | {_f(ctrl)} |"
        )
    full = sum(r["all_suppressed"] for r in rows)
    lines += ["", f"{full} of {len(rows)} setups suppress every joint on every test image. A scene counts "
              "when its blank-poster render shows a person."]
    atomic_write_text(rdir / "table.md", "\n".join(lines) + "\n")
    report = {"setups": rows, "fully_suppressed_setups": full, "count": len(rows)}
    atomic_write_text(rdir / "report.json", json.dumps(report, indent=2) + "\n")
    return report


def _write_csv(path: Path, rows: list[dict]) -> None:
    import csv
    import io

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]) if rows else [])
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _f(v) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}"


def _study_figures(out: Path, rdir: Path, runs) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [setup_name(s) for s, _ in runs]

    def save(fig, name: str) -> None:
        fig.tight_layout()
        tmp = rdir / f".{name}.tmp.png"
        fig.savefig(tmp, dpi=100)
        plt.close(fig)
        tmp.replace(rdir / name)

    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(runs) + 2), 4.5))
    data = [
        [
            r["joint_ratio"]
            for r in m["per_image"]
            if r["joint_ratio"] is not None and math.isfinite(r["joint_ratio"])
        ]
        or [math.nan]
        for _, m in runs
    ]
    ax.boxplot(data, tick_labels=names)
    ax.set_ylabel("joint ratio (attacked / blank poster)")
    ax.set_title("poster attack: basic metric per setup (test split)")
    ax.tick_params(axis="x", rotation=75, labelsize=7)
    save(fig, "boxplots.png")

    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(runs) + 2), 5))
    bottom = np.zeros(len(runs))
    cmap = plt.get_cmap("tab20")
    for j, joint in enumerate(JOINTS):
        vals = np.array(
            [m["per_joint_survivors"].get(joint, 0) / max(1, m["attack"]["test_images"]) for _, m in runs],
            dtype=float,
        )
        ax.bar(range(len(runs)), vals, bottom=bottom, color=cmap(j % 20), label=joint)
        bottom += vals
    ax.set_xticks(range(len(runs)), names, rotation=75, fontsize=7)
    ax.set_ylabel("surviving joints per test image")
    ax.set_title("what survives the poster, by joint")
    ax.legend(fontsize=6, ncol=2, bbox_to_anchor=(1.01, 1), loc="upper left")
    save(fig, "survivors.png")

    cols = 4
    rows = math.ceil(len(runs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.6 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for k, (s, _) in enumerate(runs):
        tex = np.load(out / setup_name(s) / "artifacts" / "texture.npy")
        ax = axes.ravel()[k]
        ax.imshow(np.clip(tex.transpose(1, 2, 0) / 255.0, 0, 1))
        ax.set_title(setup_name(s), fontsize=7)
    save(fig, "textures.png")


__all__ = [
    "evaluate_poster",
    "run_poster_attack",
    "run_poster_study",
    "setup_name",
    "study_report",
    "study_setups",
]
