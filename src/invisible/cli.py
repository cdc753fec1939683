"""The ``invisible`` command line (typer). Each command is a thin shell over library functions.

Commands are grouped: top-level verbs (``detect``, ``explain``) and sub-apps (``attack``, ``evaluate``,
``dataset``, ``gestures``). Command bodies import their library lazily so ``invisible --help`` is fast.
"""

from __future__ import annotations

from pathlib import Path

import typer

from ._command import fail, run_command

app = typer.Typer(no_args_is_help=True, add_completion=False,
                  help="Explain and attack human pose estimators in 2D and 3D.")
attack_app = typer.Typer(no_args_is_help=True, help="Run an adversarial attack and write a run folder.")
evaluate_app = typer.Typer(no_args_is_help=True, help="Evaluate a finished run (metrics, sweeps, videos).")
dataset_app = typer.Typer(no_args_is_help=True, help="Generate datasets (rendered people, scenes).")


@app.callback()
def _main(
    ctx: typer.Context,
    live: int = typer.Option(None, help="Serve a live page on this port (0: any free one) that follows every "
                                        "optimisation loop of the command: images, loss, sizes."),
    live_every: int = typer.Option(1, help="With --live: update the page every this many steps."),
) -> None:
    """Explain and attack human pose estimators in 2D and 3D."""
    from .runtime import tune_allocator

    tune_allocator()
    if live is not None:
        from .attacks.loop import step_hooks
        from .viewer import LiveView, step_hook

        view = LiveView(port=live)
        ctx.call_on_close(view.close)
        ctx.with_resource(step_hooks(step_hook(max(1, live_every), view=view)))
        typer.echo(f"live page at {view.url}")


app.add_typer(attack_app, name="attack")
app.add_typer(evaluate_app, name="evaluate")
app.add_typer(dataset_app, name="dataset")


# --- commands (each section owned by one concern; add new ones below, keep them thin) -------------
_RAY = typer.Option(None, help="Run on Ray (extra [ray]): auto starts a local cluster, or a cluster ADDRESS "
                               "to join; the same results as in this process (the default).")


# --- dataset people (bodies, render, data) -----------------------------------------------------------
@dataset_app.command("people")
@run_command
def dataset_people(
    count: int = typer.Option(100, help="Number of images (a larger count on the same --out extends it)."),
    out: Path = typer.Option(Path("runs/people"), help="Dataset folder; rerunning resumes."),
    size: str = typer.Option("368x432", help="Image HEIGHTxWIDTH in pixels (e.g. 368x432, 512x512)."),
    seed: int = typer.Option(0, help="Seed of every draw (person, pose, placement, camera, light, room)."),
    people_seed: int = typer.Option(0, help="Seed of the ten people."),
    random_fraction: float = typer.Option(0.5, help="Fraction of random plausible poses (else library)."),
    yaw: float = typer.Option(35.0, help="Largest turn of the person away from the camera, degrees."),
    backgrounds: Path = typer.Option(None, help="Folder of background images (default: procedural rooms)."),
    ray: str = _RAY,
    shards: int = typer.Option(None, help="With --ray: Ray tasks to split the images over (default: one per "
                                          "CPU of the cluster)."),
) -> None:
    """Render people (anny bodies in a T-shirt and trousers) with keypoints, garment masks and metadata."""
    from .data.images import parse_size
    from .data.people import PeopleDatasetConfig, create_people_dataset

    config = PeopleDatasetConfig(image_size=parse_size(size), seed=seed, people_seed=people_seed,
                                 random_pose_fraction=random_fraction, yaw_deg=(-abs(yaw), abs(yaw)),
                                 backgrounds=None if backgrounds is None else str(backgrounds))
    report = create_people_dataset(out, count, config, log=typer.echo, ray=ray, shards=shards)
    typer.echo(f"wrote {report.root}/ (images/, masks/, labels/, meta/, split.json)")


# --- detect (models, pose) ---------------------------------------------------------------------------
@app.command()
@run_command
def detect(
    images: list[Path] = typer.Argument(None, help="Image files (PNG/JPEG...). Omit with --demo."),
    size: str = typer.Option("368x432", help="Network input HEIGHTxWIDTH; 'native' keeps the image size."),
    keep_aspect: bool = typer.Option(False, help="Fit inside --size keeping the aspect ratio."),
    model: str = typer.Option("mobilenet_thin", help="mobilenet_thin (bundled) or cmu (needs --weights)."),
    weights: Path = typer.Option(None, help="Weights: a pytorch-openpose body_pose_model.pth for cmu."),
    settings: str = typer.Option("tf_pose", help="Decoding preset: tf_pose, cmu_openpose, pytorch_openpose."),
    save_maps: bool = typer.Option(False, help="Also write the raw heat maps and PAFs (.npz)."),
    demo: bool = typer.Option(False, help="Use the bundled demo photo (scikit-image's astronaut)."),
    max_pixels: int = typer.Option(64_000_000, help="Refuse images with more pixels than this."),
    out: Path = typer.Option(Path("runs/detect"), help="Run folder to write."),
) -> None:
    """Detect people and draw their skeletons; writes drawings, COCO-format people JSON and metrics."""
    from .data.images import parse_size
    from .experiments.detect import run_detect
    from .models import load_model
    from .pose.settings import DecodeSettings

    paths = list(images or [])
    if not paths and not demo:
        fail("give one or more IMAGE files, or --demo")
    target = None if size == "native" else parse_size(size)
    DecodeSettings.preset(settings)
    net = load_model(model, weights)
    if demo:
        paths.append(_demo_image(out))
    config = {"command": "detect", "images": [str(p) for p in paths], "size": size,
              "keep_aspect": keep_aspect, "model": model, "weights": str(weights) if weights else None,
              "settings": settings, "save_maps": save_maps}
    results = run_detect(net, paths, out, target, keep_aspect, save_maps, settings, config, max_pixels)
    for r in results:
        typer.echo(f"{r.path}: {len(r.people)} people")
    typer.echo(f"wrote {out}/ (figures/, artifacts/people.json, metrics.json)")


def _demo_image(out: Path) -> Path:
    """Write scikit-image's astronaut photo (public domain, NASA) to OUT/input/astronaut.png."""
    import torch
    from skimage import data as skdata

    from .data.images import save_image

    path = out / "input" / "astronaut.png"
    if not path.is_file():
        save_image(torch.from_numpy(skdata.astronaut().copy()).permute(2, 0, 1).float(), path)
    return path


# --- explain (attribution) ---------------------------------------------------------------------------
@app.command()
@run_command
def explain(
    image: Path = typer.Argument(..., help="Image file (PNG/JPEG...)."),
    joint: str = typer.Option(..., help="OpenPose part to explain, e.g. RElbow."),
    method: str = typer.Option("saliency,grad_input,integrated_gradients",
                               help="Comma-separated: saliency, grad_input, integrated_gradients, occlusion, "
                                    "smoothgrad, deeplift, lrp, shapley."),
    occlude: list[str] = typer.Option([], help="Black rectangle x,y,w,h (input pixels); repeatable."),
    set_: list[str] = typer.Option([], "--set", help="Method option METHOD.OPTION=VALUE, e.g. "
                                                       "integrated_gradients.steps=32; repeatable."),
    size: str = typer.Option("368x432", help="Network input HEIGHTxWIDTH; 'native' keeps the image size."),
    keep_aspect: bool = typer.Option(False, help="Fit inside --size keeping the aspect ratio."),
    quantile: float = typer.Option(0.99, help="Heat-map quantile a cell must reach to join the target mask."),
    edges: str = typer.Option("canny", help="Edges drawn under attributions: canny or sobel."),
    model: str = typer.Option("mobilenet_thin", help="mobilenet_thin (bundled) or cmu (needs --weights)."),
    weights: Path = typer.Option(None, help="Weights: a pytorch-openpose body_pose_model.pth for cmu."),
    out: Path = typer.Option(Path("runs/explain"), help="Run folder to write."),
) -> None:
    """Attribute a joint's heat-map peak to input pixels; writes figures, raw .npy attributions, metrics."""
    from .attribution.occlusion_study import parse_rect
    from .data.images import parse_size
    from .experiments.explain import parse_methods, parse_options, run_explain
    from .models import load_model

    methods, options = parse_methods(method), parse_options(set_)
    rects = [parse_rect(r) for r in occlude]
    target = None if size == "native" else parse_size(size)
    net = load_model(model, weights)
    config = {"command": "explain", "image": str(image), "joint": joint, "methods": methods,
              "options": options, "occlude": [list(r) for r in rects], "size": size,
              "keep_aspect": keep_aspect, "quantile": quantile, "edges": edges, "model": model,
              "weights": str(weights) if weights else None}
    result = run_explain(net, image, joint, methods, out, config, target, keep_aspect, rects, options,
                         quantile, edges)
    for name, a in result.attributions.items():
        gap = "" if a.relative_gap is None else f", completeness gap {100 * float(a.relative_gap[0]):.2g}%"
        typer.echo(f"{name}: {a.seconds:.1f} s{gap}")
    typer.echo(f"wrote {out}/ (figures/explain.png, artifacts/*.npy, metrics.json)")


# --- attack single|masked|universal|invisible, evaluate universal (attacks, 2D noise) -----------------
_MODEL = typer.Option("mobilenet_thin", "--model", help="mobilenet_thin (bundled) or cmu (needs --weights).")
_WEIGHTS = typer.Option(None, help="Weights: a pytorch-openpose body_pose_model.pth for cmu.")
_TARGET_IMAGE = typer.Option(None, help="A photo of a person in the wanted pose (network output = target).")
_TARGET_POSE = typer.Option(None, help='A drawn pose: JSON with "size" (H, W) and "people", each a map '
                                       'of joint name to (x, y) pixels.')
_LOSS = typer.Option(None, help="target, suppress, suppress_literal (thesis eq. 4.8 on all 57 channels) or "
                                "kl; default: target with a target, else suppress.")
_PART = typer.Option("all", help="Channels of the L2 losses: all, heatmaps or pafs.")
_BACKGROUND = typer.Option("exclude", help="Background map in suppression: exclude, towards_one, literal.")
_EPS = typer.Option(16.0, help="Budget radius in 0..255 pixel units (16 = 16/255).")
_NORM = typer.Option("linf", help="Budget norm: linf, l2 or none (images stay in 0..255).")
_SEED = typer.Option(0, help="Seed of the data split, order and random start (recorded in config.yaml).")
_DECODE = typer.Option("tf_pose", "--settings", help="Decoding: tf_pose, cmu_openpose or pytorch_openpose.")
_RADIUS = typer.Option(30.0, help="Distance-metric radius in pixels.")
_TARGET_RADIUS = typer.Option(10.0, help="A target joint is matched within this many pixels.")
_PGD_INIT = typer.Option("zeros", "--init", help="zeros (IGSM) or uniform (PGD: random start in the budget).")


def _library_names(kw: dict) -> dict:
    """CLI option names -> library argument names (``--model`` -> model_name, ``--settings`` -> decode)."""
    kw["model_name"], kw["decode_settings"] = kw.pop("model"), kw.pop("settings")
    return kw


def _attack_single(command: str, **kw) -> None:
    from .experiments.noise_runs import attack_single_command

    summary = attack_single_command(command=command, **_library_names(kw))
    s = summary["summary"]
    a = summary["attack"]
    line = (f"joints {s['joints_clean']['mean']:.1f} -> {s['joints_attacked']['mean']:.1f} per image, "
            f"total-fail {s['total_fail']['mean']:.2f}, L_inf {a['linf']:.1f}, loss {a['loss']:.4g}")
    if "target_match" in s:
        line += f", target pose matched on {100 * s['target_match']['mean']:.0f}% of images"
    typer.echo(line)
    typer.echo(f"wrote {kw['out']}/ (artifacts/delta.npy|png, figures/before_after_*.png, metrics.json)")


@attack_app.command("single")
@run_command
def attack_single(
    images: list[Path] = typer.Argument(..., help="Image files; each gets its own perturbation."),
    target_image: Path = _TARGET_IMAGE, target_pose: Path = _TARGET_POSE,
    mask: Path = typer.Option(None, help="Optional PNG: white where the image may change."),
    loss: str = _LOSS, part: str = _PART, background: str = _BACKGROUND,
    steps: int = typer.Option(100, help="IGSM iterations N."),
    step_size: float = typer.Option(1.0, help="Signed-gradient step per iteration, 0..255 units."),
    eps: float = _EPS, norm: str = _NORM,
    optimizer: str = typer.Option("sign", help="sign (IGSM/PGD), adam or sgd."), init: str = _PGD_INIT,
    size: str = typer.Option("368x432", help="Images are resized to HEIGHTxWIDTH."),
    seed: int = _SEED, model: str = _MODEL, weights: Path = _WEIGHTS, settings: str = _DECODE,
    radius: float = _RADIUS, target_radius: float = _TARGET_RADIUS,
    out: Path = typer.Option(Path("runs/attack-single"), help="Run folder (rerun resumes)."),
) -> None:
    """Single-image attack (IGSM-T-N, eq. 4.4): move joints to a target pose, or suppress the pose."""
    _attack_single("single", **locals())


@attack_app.command("masked")
@run_command
def attack_masked(
    images: list[Path] = typer.Argument(..., help="Image files; each gets its own perturbation."),
    mask: Path = typer.Option(..., help="PNG: white where the image may change (e.g. the clothing)."),
    target_image: Path = _TARGET_IMAGE, target_pose: Path = _TARGET_POSE,
    loss: str = _LOSS, part: str = _PART, background: str = _BACKGROUND,
    steps: int = typer.Option(100, help="IGSM iterations N."),
    step_size: float = typer.Option(1.0, help="Signed-gradient step per iteration, 0..255 units."),
    eps: float = typer.Option(255.0, help="Budget radius in 0..255 units (default: free inside the mask)."),
    norm: str = _NORM, optimizer: str = typer.Option("sign", help="sign (IGSM/PGD), adam or sgd."),
    init: str = _PGD_INIT,
    size: str = typer.Option("368x432", help="Images are resized to HEIGHTxWIDTH."),
    seed: int = _SEED, model: str = _MODEL, weights: Path = _WEIGHTS, settings: str = _DECODE,
    radius: float = _RADIUS, target_radius: float = _TARGET_RADIUS,
    out: Path = typer.Option(Path("runs/attack-masked"), help="Run folder (rerun resumes)."),
) -> None:
    """Masked single-image attack (eq. 4.6): the change is restricted to a mask, e.g. the clothing."""
    _attack_single("masked", **locals())


def _attack_universal(invisible: bool, **kw) -> None:
    from .experiments.noise_runs import attack_universal_command

    summary = attack_universal_command(invisible=invisible, **_library_names(kw))
    s, a = summary["summary"], summary["attack"]
    line = (f"test split ({summary['test_images']} images): total-fail {s['total_fail']['mean']:.2f}, "
            f"joint ratio {s['joint_ratio']['mean']:.2f}; L_inf {a['linf']:.1f}; "
            f"{a['images_per_second']:.1f} images/s")
    if "target_match" in s:
        line += f"; target pose on {100 * s['target_match']['mean']:.0f}% of test images"
    typer.echo(line)
    typer.echo(f"wrote {kw['out']}/ (artifacts/delta.npy|png, figures/, metrics.json, checkpoints/)")


_IMAGES_DIR = typer.Option(None, "--images", help="Training data: a folder of images.")
_COCO = typer.Option(None, help="Training data: a COCO person_keypoints_*.json (needs --coco-images).")
_COCO_IMAGES = typer.Option(None, help="Folder with the COCO images.")
_RENDERED = typer.Option(None, help="Training data: a rendered people dataset ('invisible dataset people'); "
                                    "its own train/test split, or all of it with --test-images.")
_CLOTHING = typer.Option(False, help="With --rendered: the pattern only on each image's T-shirt mask.")
_TEST_IMAGES = typer.Option(None, help="A separate held-out folder (else --test-fraction of the data); with "
                                       "--rendered also a second rendered dataset (e.g. unseen people).")
_TEST_FRACTION = typer.Option(0.1, help="Held-out share of the data for the test split.")
_MAX_IMAGES = typer.Option(None, help="Use at most this many images.")
_EPOCHS = typer.Option(1, help="Epochs over the training split (thesis: 1).")
_STEPS = typer.Option(None, help="Total optimiser steps (overrides --epochs).")
_BATCH = typer.Option(16, help="Images per step (thesis: 16).")
_LR = typer.Option(1.0, help="Step size in 0..255 units (Adam lr or signed step).")
_UOPT = typer.Option("adam", help="adam, sign or sgd.")
_INIT = typer.Option("zeros", help="zeros or uniform (random start inside the budget).")
_USIZE = typer.Option("368x432", help="Images are resized to HEIGHTxWIDTH.")
_UMASK = typer.Option(None, help="PNG: the pattern only where white (e.g. a 'figure').")
_SWEEP = typer.Option(False, help="Also sweep scale, rotation and translation of the pattern.")
_JSCALE = typer.Option("1,1", help="Training jitter: pattern zoom MIN,MAX per step (e.g. 0.75,1.5).")
_JANGLE = typer.Option(0.0, help="Training jitter: maximum |rotation| of the pattern in degrees.")
_JSHIFT = typer.Option(0.0, help="Training jitter: maximum |shift| of the pattern in pixels (x and y).")


@attack_app.command("universal")
@run_command
def attack_universal(
    target_image: Path = _TARGET_IMAGE, target_pose: Path = _TARGET_POSE,
    images: Path = _IMAGES_DIR, coco: Path = _COCO, coco_images: Path = _COCO_IMAGES,
    test_images: Path = _TEST_IMAGES, test_fraction: float = _TEST_FRACTION, max_images: int = _MAX_IMAGES,
    mask: Path = _UMASK, loss: str = _LOSS, part: str = _PART, background: str = _BACKGROUND,
    epochs: int = _EPOCHS, steps: int = _STEPS, batch_size: int = _BATCH, lr: float = _LR,
    eps: float = _EPS, norm: str = _NORM, optimizer: str = _UOPT, init: str = _INIT, size: str = _USIZE,
    seed: int = _SEED, model: str = _MODEL, weights: Path = _WEIGHTS, settings: str = _DECODE,
    radius: float = _RADIUS, target_radius: float = _TARGET_RADIUS, sweep: bool = _SWEEP,
    jitter_scale: str = _JSCALE, jitter_angle: float = _JANGLE, jitter_shift: float = _JSHIFT,
    rendered: Path = _RENDERED, clothing_mask: bool = _CLOTHING,
    out: Path = typer.Option(Path("runs/attack-universal"), help="Run folder (rerun resumes)."),
) -> None:
    """Universal targeted noise (eq. 4.7): one pattern that makes every image yield the target pose."""
    _attack_universal(False, **locals())


@attack_app.command("invisible")
@run_command
def attack_invisible(
    images: Path = _IMAGES_DIR, coco: Path = _COCO, coco_images: Path = _COCO_IMAGES,
    test_images: Path = _TEST_IMAGES, test_fraction: float = _TEST_FRACTION, max_images: int = _MAX_IMAGES,
    mask: Path = _UMASK, loss: str = _LOSS, part: str = _PART, background: str = _BACKGROUND,
    epochs: int = _EPOCHS, steps: int = _STEPS, batch_size: int = _BATCH, lr: float = _LR,
    eps: float = _EPS, norm: str = _NORM, optimizer: str = _UOPT, init: str = _INIT, size: str = _USIZE,
    seed: int = _SEED, model: str = _MODEL, weights: Path = _WEIGHTS, settings: str = _DECODE,
    radius: float = _RADIUS, sweep: bool = _SWEEP,
    jitter_scale: str = _JSCALE, jitter_angle: float = _JANGLE, jitter_shift: float = _JSHIFT,
    rendered: Path = _RENDERED, clothing_mask: bool = _CLOTHING,
    out: Path = typer.Option(Path("runs/attack-invisible"), help="Run folder (rerun resumes)."),
) -> None:
    """Universal invisibility noise: one pattern under which no pose is detected on any image."""
    _attack_universal(True, **locals())


@evaluate_app.command("universal")
@run_command
def evaluate_universal(
    run: Path = typer.Argument(..., help="A run folder of 'attack universal' or 'attack invisible'."),
    images: Path = typer.Option(None, "--images", help="Evaluate on this folder instead of the test split."),
    sweep: bool = typer.Option(True, help="Sweep scale (0.5-2), rotation (0-330 deg) and translation."),
    mask: Path = typer.Option(None, help="PNG: also evaluate the pattern cut out by this mask."),
    explain_joint: str = typer.Option(None, "--explain", help="Joint whose saliency is drawn with and "
                                                              "without the pattern, e.g. Nose."),
    out: Path = typer.Option(None, help="Run folder to write (default RUN/evaluate)."),
) -> None:
    """Evaluate a universal pattern: metrics on held-out images, robustness sweeps, mask cut-out, saliency."""
    from .experiments.noise_runs import evaluate_universal_command

    result = evaluate_universal_command(run, out=out, images=images, sweep=sweep, mask=mask,
                                        explain_joint=explain_joint)
    s = result["full_pattern"]
    typer.echo(f"total-fail {s['total_fail']['mean']:.2f}, joint ratio {s['joint_ratio']['mean']:.2f}")
    for kind, r in result.get("robustness", {}).items():
        typer.echo(f"{kind}: wanted output survives over {r['surviving_range']}")
    typer.echo(f"wrote {out or run / 'evaluate'}/")


# --- evaluate transfer (estimators: a second, independent estimator) ---------------------------------
@evaluate_app.command("transfer")
@run_command
def evaluate_transfer(
    run: Path = typer.Argument(..., help="An attack run folder (stored eval images, or a 2D noise run)."),
    estimator: str = typer.Option("blazepose", help="Estimator to transfer to: blazepose (extra [transfer]), "
                                                    "mobilenet_thin or cmu."),
    model: str = typer.Option(None, help="White-box network; default: the run's own."),
    weights: Path = typer.Option(None, help="White-box weights; default: the run's own."),
    settings: str = typer.Option(None, help="White-box decoding preset; default: the run's own."),
    radius: float = typer.Option(30.0, help="Distance-metric radius in pixels."),
    alpha: float = typer.Option(0.2, help="PCK threshold as a fraction of the torso."),
) -> None:
    """Re-run an attack's clean and attacked images through another estimator; metrics side by side."""
    from .experiments.transfer import transfer_command

    result = transfer_command(run, estimator=estimator, model=model, weights=weights,
                              decode_settings=settings, radius=radius, alpha=alpha)
    names, sbs = result["estimators"], result["side_by_side"]
    for key in ("joint_ratio", "total_fail", "distance_clean"):
        typer.echo(f"{key}: {names['white_box']} {sbs[key]['white_box']:.3f}, "
                   f"{names['black_box']} {sbs[key]['black_box']:.3f}")
    typer.echo(f"wrote {run / 'transfer' / names['black_box']}/ (metrics.json, metrics.csv, figures/)")


# --- view (viewer) -----------------------------------------------------------------------------------
@app.command()
def view(
    run_dir: Path = typer.Argument(..., help="A run folder (config.yaml, metrics.json, figures/, ...)."),
    port: int = typer.Option(8080, help="TCP port; the next free one if taken, 0 for any free one."),
    host: str = typer.Option("127.0.0.1", help="Address to listen on; loopback unless --allow-remote."),
    allow_remote: bool = typer.Option(False, help="Allow a non-loopback --host (the network sees the run)."),
) -> None:
    """Serve an interactive page of a run (meshes, saliency, cameras, frames, 2D panels) until Ctrl-C."""
    import warnings

    from ._checks import InvisibleError

    try:
        from .viewer import RunViewer

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            viewer = RunViewer(run_dir, host=host, port=port, allow_remote=allow_remote)
    except InvisibleError as exc:
        fail(str(exc))
    for w in caught:
        typer.secho(f"warning: {w.message}", fg="yellow", err=True)
    for note in viewer.contents.problems:
        typer.secho(f"note: {note}", fg="yellow", err=True)
    try:  # a Ctrl-C that lands between the message and serve_forever's own handler stops cleanly too
        typer.echo(f"serving {run_dir} at {viewer.url} (Ctrl-C to stop)")
        viewer.serve_forever()
    except KeyboardInterrupt:
        viewer.stop()


# --- dataset cloth (bodies.cloth: the T-shirt simulated with Newton) ---------------------------------
@dataset_app.command("cloth")
@run_command
def dataset_cloth(
    motion: str = typer.Option("run", help="Gait: run or walk."),
    frames: int = typer.Option(30, help="Frames to simulate (a larger count on the same --out extends it)."),
    cycle_frames: int = typer.Option(30, help="Frames per gait cycle (the motion loops past it)."),
    person: int = typer.Option(0, help="Which of the ten people (0..9)."),
    people_seed: int = typer.Option(0, help="Seed of the ten people."),
    substeps: int = typer.Option(10, help="Solver steps per frame."),
    iterations: int = typer.Option(10, help="VBD iterations per solver step."),
    out: Path = typer.Option(Path("runs/cloth"), help="Run folder; rerunning resumes."),
) -> None:
    """Simulate the T-shirt as cloth on a walking or running person (needs the [cloth] extra)."""
    from .experiments.cloth_runs import simulate_cloth_command

    simulate_cloth_command(out, motion, frames, cycle_frames, person, people_seed, substeps, iterations,
                           log=typer.echo)
    typer.echo(f"wrote {out}/ (artifacts/tshirt_frames.npz, metrics.json, frames.csv)")


# --- dataset tshirt (data.dressed: the T-shirt training set, skinned or simulated cloth) --------------
@dataset_app.command("tshirt")
@run_command
def dataset_tshirt(
    samples: int = typer.Option(2000, help="Samples, split 9:1 by person and pose (a larger count extends)."),
    size: str = typer.Option("512x512", help="Render HEIGHTxWIDTH in pixels."),
    motion: str = typer.Option(None, help="Poses from a gait's frames: run or walk (or running, walking); "
                               "default: library and random poses."),
    simulate: bool = typer.Option(False, "--simulate/--skinned", help="With --motion: the T-shirt simulated "
                                  "as cloth (the [cloth] extra) or skinned to the body."),
    frames: int = typer.Option(30, help="Motion frames in the pose pool (after --warmup)."),
    cycle_frames: int = typer.Option(30, help="Frames per gait cycle (the motion loops past it)."),
    warmup: int = typer.Option(5, help="Motion frames played (and simulated) before the pool starts."),
    people: int = typer.Option(10, help="Distinct people."),
    test_people: int = typer.Option(2, help="People held out for the test split."),
    test_fraction: float = typer.Option(0.1, help="Share of test samples and of held-out poses / phases."),
    backgrounds: int = typer.Option(48, help="Rendered rooms per bank (train and test)."),
    seed: int = typer.Option(0, help="Seed of the draws (cameras, lights, poses, backgrounds)."),
    people_seed: int = typer.Option(0, help="Seed of the people."),
    substeps: int = typer.Option(10, help="Cloth solver steps per frame (--simulate)."),
    iterations: int = typer.Option(10, help="VBD iterations per solver step (--simulate)."),
    out: Path = typer.Option(Path("runs/dressed"), help="Dataset folder; rerunning resumes or extends."),
) -> None:
    """Dressed people for the T-shirt attack: layers per sample; with --motion --simulate, cloth T-shirts."""
    from .data.images import parse_size
    from .experiments.tshirt_runs import dataset_tshirt_command

    root = dataset_tshirt_command(out=out, samples=samples, size=parse_size(size), motion=motion,
                                  simulate=simulate, frames=frames, cycle_frames=cycle_frames, warmup=warmup,
                                  people=people, test_people=test_people, test_fraction=test_fraction,
                                  backgrounds=backgrounds, seed=seed, people_seed=people_seed,
                                  substeps=substeps, iterations=iterations, log=typer.echo)
    extra = ", cloth.json, garments/" if simulate else ""
    typer.echo(f"wrote {root}/ (samples/, meta/, backgrounds.npz, split.json{extra})")


# --- dataset poster, attack poster, attack poster-study (poster attack) ------------------------------
@dataset_app.command("poster")
@run_command
def dataset_poster(
    variant: str = typer.Option("all", help="all, same_distance, same_rotation or same_distance_rotation "
                                            "(thesis table 4.1 ranges)."),
    count: int = typer.Option(2000, help="Number of scenes (a larger count on the same --out extends it)."),
    out: Path = typer.Option(..., help="Dataset folder (rerun resumes)."),
    spp: int = typer.Option(64, help="Path tracer samples per pixel."),
    processes: int = typer.Option(1, help="Render in this many worker processes."),
    seed: int = typer.Option(0, help="Seed of every draw and of the 9:1 split (recorded in config.yaml)."),
    legacy_xml: bool = typer.Option(False, help="Also write each scene in the Mitsuba 0.6.0 format."),
    people: str = typer.Option("anny", help="anny (ten people, ten poses) or stand_in (a box figure)."),
    texture_size: str = typer.Option("128x128", help="HEIGHTxWIDTH of the poster texture the saved "
                                                     "homographies map from."),
    poster_size: str = typer.Option("59.4x42", help="HEIGHTxWIDTH of the poster in cm (A2 portrait; "
                                                    "42x59.4 is A2 landscape)."),
) -> None:
    """Render poster scenes with Mitsuba 3: XML, EXR, PNG, poster mask and homography per sample."""
    from .data.images import parse_size
    from .data.poster_geometry import PosterSettings, parse_poster_size
    from .data.poster_scenes import SceneSettings, create_poster_dataset

    height_cm, width_cm = parse_poster_size(poster_size)
    settings = SceneSettings(spp=spp, people=people, seed=seed, texture_size=parse_size(texture_size),
                             poster=PosterSettings(width_cm=width_cm, height_cm=height_cm))
    report = create_poster_dataset(out, variant, count, settings, processes=processes,
                                   legacy_xml=legacy_xml)
    typer.echo(f"{report.rendered} rendered, {report.skipped} already there, "
               f"{report.seconds_per_render:.2f} s per render; split {len(report.train)} train / "
               f"{len(report.test)} test")
    typer.echo(f"wrote {out}/ (scenes/, renders/, masks/, meta/, split.json)")


_P_STEPS = typer.Option(200, help="Adam steps.")
_P_BATCH = typer.Option(4, help="Scenes per step.")
_P_LR = typer.Option(2.0, help="Adam learning rate in 0..255 texture units.")
_P_SCHEDULE = typer.Option("constant", help="Learning-rate schedule: constant, or cosine (lr down to 0 at "
                                             "--steps).")
_P_CROP = typer.Option("224x160", help="Train on HEIGHTxWIDTH windows around the poster (a speed-up; the "
                                       "test split is evaluated on full images), or none.")
_P_MAX_TRAIN = typer.Option(None, help="Use only the first this many training scenes.")
_P_TEXSIZE = typer.Option("data", help="HEIGHTxWIDTH texels of the optimised poster, or data (the dataset's, "
                                        "128x128); a coarse texture such as 32x32 generalises better.")
_P_MARGIN = typer.Option(0.0, help="Hinge of the loss in map units: values within +-MARGIN of 0 cost nothing "
                                   "(0 = the thesis's L2; 0.03 sits under the decoder's 0.05 thresholds).")


def _crop(text: str):
    from .data.images import parse_size

    return None if text == "none" else parse_size(text)


def _poster_texture(text: str):
    from .data.images import parse_size

    return None if text == "data" else parse_size(text)


@attack_app.command("poster")
@run_command
def attack_poster(
    dataset: Path = typer.Option(..., help="A poster dataset folder ('invisible dataset poster')."),
    interp: str = typer.Option("bilinear", help="Warp interpolation: bilinear or nearest."),
    loss: str = typer.Option("heat_paf", help="heat_paf (suppress heat maps + PAFs) or paf (PAFs only)."),
    margin: float = _P_MARGIN, texture_size: str = _P_TEXSIZE,
    steps: int = _P_STEPS, batch_size: int = _P_BATCH, lr: float = _P_LR, lr_schedule: str = _P_SCHEDULE,
    texture_init: str = typer.Option("grey", help="grey or uniform (seeded)."),
    eot_brightness: float = typer.Option(0.0, help="EOT: brightness shift range, 0..255 units."),
    eot_contrast: float = typer.Option(0.0, help="EOT: contrast factor range (0.2 = 0.8..1.2)."),
    eot_noise: float = typer.Option(0.0, help="EOT: Gaussian noise std, 0..255 units."),
    eot_shift: float = typer.Option(0.0, help="EOT: the print slides on the poster by up to this fraction "
                                    "of its width and height (0..0.5)."),
    eot_scale: float = typer.Option(0.0, help="EOT: the print's scale range (0.1 = 0.9..1.1)."),
    eot_rotation: float = typer.Option(0.0, help="EOT: the print turns in its plane by up to this, degrees."),
    train_crop: str = _P_CROP, max_train: int = _P_MAX_TRAIN, seed: int = _SEED,
    model: str = _MODEL, weights: Path = _WEIGHTS,
    out: Path = typer.Option(Path("runs/attack-poster"), help="Run folder (rerun resumes)."),
) -> None:
    """Optimise a poster texture that hides the person holding it; evaluated on the test split."""
    from .attacks.poster import EOTSettings
    from .experiments.poster_runs import run_poster_attack
    from .models import load_model

    eot = EOTSettings(eot_brightness, eot_contrast, eot_noise, eot_shift, eot_scale, eot_rotation)
    s = run_poster_attack(load_model(model, weights), dataset, out, interp=interp, loss=loss, margin=margin,
                          steps=steps, batch_size=batch_size, lr=lr, lr_schedule=lr_schedule,
                          texture_init=texture_init, eot=eot,
                          seed=seed, train_crop=_crop(train_crop), max_train=max_train,
                          texture_size=_poster_texture(texture_size))
    a, m = s["attack"], s["summary"]
    typer.echo(f"test split ({a['test_images']} scenes): joint ratio {m['joint_ratio']['mean']:.3f} (median "
               f"{m['joint_ratio']['median']:.3f}), total-fail {m['total_fail']['mean']:.2f}; "
               f"{a['seconds_per_step']:.2f} s/step")
    typer.echo(f"wrote {out}/ (artifacts/texture.png|npy, figures/, metrics.json, checkpoints/)")


@attack_app.command("poster-study")
@run_command
def attack_poster_study(
    datasets: Path = typer.Option(..., help="Folder with one poster dataset per variant: DATASETS/VARIANT."),
    variants: str = typer.Option("all,same_distance,same_rotation,same_distance_rotation",
                                 help="Comma-separated variants (4 variants x 2 interpolations x 2 losses)."),
    margin: float = _P_MARGIN, texture_size: str = _P_TEXSIZE,
    steps: int = _P_STEPS, batch_size: int = _P_BATCH, lr: float = _P_LR, lr_schedule: str = _P_SCHEDULE,
    train_crop: str = _P_CROP, max_train: int = _P_MAX_TRAIN, seed: int = _SEED,
    ray: str = _RAY,
    model: str = _MODEL,
    out: Path = typer.Option(Path("runs/poster-study"), help="Study folder: a run per setup + report/."),
) -> None:
    """The poster study: every dataset x interpolation x loss (16 runs, each resumable), then one report."""
    from .experiments.poster_runs import run_poster_study
    from .models import load_model

    net = None if ray else load_model(model)
    names = [v.strip() for v in variants.split(",")]
    report = run_poster_study(net, datasets, out, variants=names, ray=ray, model_name=model,
                              log=typer.echo, margin=margin, steps=steps, batch_size=batch_size, lr=lr,
                              lr_schedule=lr_schedule, seed=seed,
                              train_crop=_crop(train_crop), max_train=max_train,
                              texture_size=_poster_texture(texture_size))
    typer.echo(f"{report['fully_suppressed_setups']} of {report['count']} setups suppress every joint on "
               f"every test scene; table in {out}/report/table.md")


# --- report (experiments) ----------------------------------------------------------------------------
@app.command()
def report(
    runs: list[Path] = typer.Argument(..., help="Run folders to put in the report."),
    out: Path = typer.Option(Path("runs/report.html"), help="HTML file to write (self-contained)."),
    title: str = typer.Option("invisible report", help="Page title."),
) -> None:
    """Build one self-contained HTML page (metrics tables, embedded figures, configs) for run folders."""
    from ._checks import InvisibleError
    from .experiments.report import build_report

    try:
        path = build_report(runs, out, title)
    except InvisibleError as exc:
        fail(str(exc))
    typer.echo(f"wrote {path}")


# --- demo (experiments) ------------------------------------------------------------------------------
@app.command()
@run_command
def demo(
    out: Path = typer.Option(Path("runs/demo"), help="Folder for the demo's run folders and report.html."),
    quick: bool = typer.Option(False, help="Smallest counts (seconds per stage; used by the tests)."),
) -> None:
    """The main job on the embedded defaults: detect, explain, attack, and an HTML report (minutes)."""
    from .experiments.demo import run_demo

    path = run_demo(out, quick, echo=typer.echo)
    typer.echo(f"wrote {path}")


# --- reproduce (experiments.reproduce: the thesis's chapters as stages) --------------------------------
@app.command()
@run_command
def reproduce(
    chapter: str = typer.Argument(..., help="chapter3, chapter4, chapter5 or all (or a comma-separated "
                                            "list)."),
    scale: str = typer.Option("quick", help="quick (minutes per chapter) or paper (the thesis's settings)."),
    out: Path = typer.Option(None, help="Folder for the stages' run folders, summary/ and report.html "
                                        "(default runs/reproduce-SCALE); rerunning skips finished stages."),
    dry_run: bool = typer.Option(False, help="Print every stage's command and exit."),
) -> None:
    """The thesis's experiments as stages of ordinary commands, and a table of our numbers beside its own."""
    import shlex

    from .experiments.reproduce import parse_chapters, run_reproduce, scale_named, stages_for

    chapters, sc = parse_chapters(chapter), scale_named(scale)
    out = out if out is not None else Path(f"runs/reproduce-{sc.name}")
    if dry_run:
        for st in stages_for(chapters, sc):
            line = shlex.join(["invisible", *st.args(out)]) if st.args else f"(Python step) {st.what}"
            typer.echo(f"{st.name}: {line}")
        return
    result = run_reproduce(chapters, sc, out, echo=typer.echo)
    typer.echo(f"wrote {out}/report.html and {out}/summary/ (comparison.md, metrics.json)")
    if result["failed"]:
        fail(f"{len(result['failed'])} stage(s) failed or blocked: {', '.join(result['failed'])} "
             "(see the report's Stages table); rerun to retry them")


# --- attack tshirt, evaluate tshirt (garment texture through precomputed rendering) -------------------
@attack_app.command("tshirt")
@run_command
def attack_tshirt(
    loss: str = typer.Option("kl", help="l2 (suppression), l2_laplacian (+ 0.01 colour Laplacian) or kl; "
                                        "several (l2,l2_laplacian,kl): a sweep, each into OUT/LOSS."),
    ray: str = _RAY,
    epochs: int = typer.Option(3, help="Epochs over the training split (thesis: 3)."),
    samples: int = typer.Option(None, help="Dressed-people samples (9:1 train/test by person and pose); "
                                "default 2000 for a new dataset, an existing --dataset as it is."),
    garments: str = typer.Option("tshirt", help="tshirt, or outfit (T-shirt + trousers)."),
    dataset: Path = typer.Option(None, help="Dataset folder (default: next to --out), e.g. from 'dataset "
                                 "tshirt'; an existing one keeps its settings, --samples extends it."),
    test_dataset: Path = typer.Option(None, help="Test on this dataset's test split instead (same size), "
                                      "e.g. train on skinned and test on simulated T-shirts."),
    size: str = typer.Option(None, help="Render HEIGHTxWIDTH of a new dataset (default 512x512)."),
    downsample: int = typer.Option(1, help="The network sees the renders average-pooled by this factor."),
    batch_size: int = typer.Option(4, help="Samples per Adam step."),
    lr: float = typer.Option(0.05, help="Adam learning rate (texture RGB 0..1; betas 0.9, 0.999)."),
    texture_size: int = typer.Option(512, help="Texels per side of each UV texture."),
    tv: float = typer.Option(0.0, help="Weight of the texture's total variation (per texel)."),
    nps: float = typer.Option(0.0, help="Weight of the non-printability score (27-colour palette)."),
    light_jitter: float = typer.Option(0.2, help="EOT: light intensity scaled by U[1-j, 1+j] per sample."),
    colour_jitter: float = typer.Option(0.1, help="EOT: albedo scaled by U[1-j, 1+j] per channel."),
    seed: int = typer.Option(0, help="Seed of the data order and the augmentations."),
    data_seed: int = typer.Option(0, help="Seed of the dataset's draws."),
    checkpoint_every: int = typer.Option(0, help="Also checkpoint every N steps (0: at epoch ends only)."),
    out: Path = typer.Option(Path("runs/attack-tshirt"), help="Run folder (rerun resumes)."),
) -> None:
    """Adversarial T-shirt texture (thesis ch. 5): dressed people, Phong, random backgrounds, Adam."""
    from .data.images import parse_size
    from .experiments.tshirt_runs import attack_tshirt_command

    result = attack_tshirt_command(out=out, dataset=dataset, samples=samples,
                                   size=None if size is None else parse_size(size),
                                   loss=loss, garments=garments, epochs=epochs, batch_size=batch_size,
                                   lr=lr,
                                   texture_size=texture_size, tv=tv, nps=nps, light_jitter=light_jitter,
                                   colour_jitter=colour_jitter, seed=seed, data_seed=data_seed,
                                   checkpoint_every=checkpoint_every, downsample=downsample,
                                   test_dataset=test_dataset, log=typer.echo, ray=ray)
    for name, r in result.get("runs", {"": result}).items():
        a = r["attack"]
        train, test = r["train"]["total_fail"]["mean"], r["test"]["total_fail"]["mean"]
        typer.echo(f"{name + ': ' if name else ''}{a['steps']} steps ({a['seconds_per_step']:.2f} s/step): "
                   f"total-fail train {train:.2f}, test {test:.2f}")
    where = f"{out}/LOSS" if "runs" in result else str(out)
    typer.echo(f"wrote {where}/ (artifacts/texture.npy|texture_*.png|mesh_*.npz, metrics.json, checkpoints/)")


@evaluate_app.command("tshirt")
@run_command
def evaluate_tshirt(
    run: Path = typer.Argument(..., help="A run folder of 'attack tshirt'."),
    frames: int = typer.Option(30, help="Frames of the running video and the transfer sequences."),
    max_test: int = typer.Option(None, help="Evaluate at most this many test samples."),
    radial: bool = typer.Option(True, help="Radial analysis: 12 azimuths x 6 elevations."),
    out: Path = typer.Option(None, help="Folder to write (default RUN/evaluate)."),
) -> None:
    """Evaluate a T-shirt texture: controls, radial polar maps, transfer, running video and contact sheet."""
    from .experiments.tshirt_runs import evaluate_tshirt_command

    result = evaluate_tshirt_command(run, out=out, frames=frames, max_test=max_test, radial=radial)
    for c, s in result["conditions"].items():
        typer.echo(f"{c}: total-fail {s['total_fail']['mean']:.2f}, "
                   f"distance (gt) {s['distance_gt']['mean']:.2f}")
    typer.echo(f"wrote {out or run / 'evaluate'}/ (metrics.json, figures/, artifacts/running.mp4)")


# --- attack geometry, explain3d (garment vertex displacements; 3D saliency, body-parameter attribution) ----
explain3d_app = typer.Typer(no_args_is_help=True, help="3D attribution through the differentiable renderer.")
app.add_typer(explain3d_app, name="explain3d")


@attack_app.command("geometry")
@run_command
def attack_geometry(
    l1: float = typer.Option(0.0, help="Weight of the L1 of the displacements in mm (thesis: 1e-5, 1e-4)."),
    max_mm: float = typer.Option(None, help="Hard bound on each vertex's displacement in mm (projection)."),
    steps: int = typer.Option(40, help="Adam steps (a larger count on the same --out extends the run)."),
    lr: float = typer.Option(0.004, help="Adam step size in metres (0.004 = 4 mm)."),
    scenes: int = typer.Option(1, help="Training scenes (dressed-people draws: person, pose, camera)."),
    size: str = typer.Option("192x192", help="Render HEIGHTxWIDTH in pixels."),
    backgrounds: int = typer.Option(0, help="Procedural room backgrounds (0: plain grey)."),
    seed: int = typer.Option(0, help="Seed of the loop (data order)."),
    dataset_seed: int = typer.Option(0, help="Seed of the scenes' draws."),
    heldout_azimuths: int = typer.Option(12, help="Held-out views of scene 0: N azimuths around (0 none)."),
    heldout_offsets: str = typer.Option("", help="More held-out azimuths, deg off the training view: -10,10"),
    heldout_scenes: int = typer.Option(2, help="Held-out test-split scenes (other people, poses, cameras)."),
    out: Path = typer.Option(Path("runs/attack-geometry"), help="Run folder (rerun resumes)."),
) -> None:
    """Per-vertex T-shirt displacements against the pose network (suppression L2, optional L1 and bound)."""
    from .data.images import parse_size
    from .experiments.geometry_runs import GeometryRunConfig, parse_offsets
    from .experiments.geometry_runs import attack_geometry as run_attack

    cfg = GeometryRunConfig(scenes=scenes, image_size=parse_size(size), steps=steps, lr=lr, l1=l1,
                            max_displacement_mm=max_mm, seed=seed, dataset_seed=dataset_seed,
                            backgrounds=backgrounds, heldout_azimuths=heldout_azimuths,
                            heldout_offsets=parse_offsets(heldout_offsets), heldout_scenes=heldout_scenes)
    m = run_attack(out, cfg)
    d, jr = m["displacement"], m["metrics"]["joint_ratio"]["mean"]
    typer.echo(f"displacement mean {d['mean_mm']:.1f} mm, max {d['max_mm']:.1f} mm; joint ratio {jr:.2f}")
    for name in ("views", "scenes"):
        agg = m["heldout"][name]
        if agg:
            typer.echo(f"held-out {name}: joint ratio {agg['joint_ratio']['mean']:.2f} "
                       f"({agg['joint_ratio']['count']} images)")
    typer.echo(f"wrote {out}/ (metrics.json, figures/, artifacts/mesh_garment.npz, checkpoints/)")


@explain3d_app.command("vertices")
@run_command
def explain3d_vertices(
    joint: str = typer.Option("RWrist", help="OpenPose part whose masked peak is explained."),
    views: int = typer.Option(36, help="Cameras: 36 = elevations 0/10/20 x azimuth every 30 degrees."),
    average: str = typer.Option("both", help="both, mean_grad (eq. 5.4) or mean_mag (eq. 5.5)."),
    pose: str = typer.Option("a_pose", help="Library pose of the person."),
    person: int = typer.Option(0, help="Which of the ten people (seed 0)."),
    size: str = typer.Option("256x256", help="Render HEIGHTxWIDTH of each view in pixels."),
    distance: float = typer.Option(3.0, help="Camera distance from the body's centre in metres."),
    skip: str = typer.Option("decoded", help="Skip views where the joint is not: decoded, peak; or never."),
    out: Path = typer.Option(Path("runs/explain3d-vertices"), help="Run folder."),
) -> None:
    """3D saliency: gradients of the joint's target w.r.t. vertex positions and colours over many views."""
    from .data.images import parse_size
    from .experiments.explain3d_runs import Explain3DConfig, explain_vertices

    cfg = Explain3DConfig(joint=joint, views=views, average=average, pose=pose, person=person,
                          image_size=parse_size(size), distance_m=distance, skip=skip)
    m = explain_vertices(out, cfg)
    top = m["top_bones"].get("vertices_mean_mag", [])[:3]
    typer.echo(f"{m['views_used']}/{m['views']} views used; top bones: "
               + ", ".join(f"{b['bone']} {b['share']:.0%}" for b in top))
    typer.echo(f"wrote {out}/ (artifacts/saliency_*.npy, mesh.npz, cameras.json, figures/)")


@explain3d_app.command("body-params")
@run_command
def explain3d_body_params(
    joint: str = typer.Option("RWrist", help="OpenPose part whose masked peak is explained."),
    pose: str = typer.Option("a_pose", help="Library pose of the gradients (SMPL: t_pose, a_pose)."),
    body: str = typer.Option("anny", help="Body model: anny, or smpl (needs --smpl-model and smplx)."),
    smpl_model: Path = typer.Option(None, help="SMPL model file (.pkl, smplx's format) for --body smpl."),
    smpl_pose: Path = typer.Option(None, help="SMPL only: .npy of the 72 pose parameters instead of --pose."),
    protocol_bone: str = typer.Option(None, help="Thesis protocol: all axis-angles near 0, this bone's set."),
    protocol_component: str = typer.Option("x", help="Axis-angle component of --protocol-bone: x, y or z."),
    protocol_value: float = typer.Option(0.2, help="Value of that component in radians."),
    views: int = typer.Option(4, help="Cameras: azimuths evenly spaced at elevation 10 degrees."),
    person: int = typer.Option(0, help="Which of the ten people (seed 0)."),
    size: str = typer.Option("256x256", help="Render HEIGHTxWIDTH of each view in pixels."),
    seed: int = typer.Option(0, help="Seed of the protocol's jitter."),
    out: Path = typer.Option(Path("runs/explain3d-body-params"), help="Run folder."),
) -> None:
    """Attribution to the body's pose parameters (anny: per bone, + phenotype sliders; SMPL: 24 x 3)."""
    from .data.images import parse_size
    from .experiments.explain3d_runs import BodyParamsConfig, explain_body_params

    cfg = BodyParamsConfig(joint=joint, pose=pose, body=body, smpl_model=smpl_model and str(smpl_model),
                           smpl_pose=smpl_pose and str(smpl_pose), protocol_bone=protocol_bone,
                           protocol_component=protocol_component, protocol_value=protocol_value,
                           views=views, person=person, image_size=parse_size(size), seed=seed)
    m = explain_body_params(out, cfg)
    typer.echo(f"{m['views_used']}/{m['views']} views used; top bones: "
               + ", ".join(r["bone"] for r in m["top_bones_saliency"][:5]))
    typer.echo(f"wrote {out}/ (bones.csv, {'phenotype.csv, ' if m['phenotype'] else ''}"
               "figures/pose_parameters.png)")


# --- gestures (data.gestures, models.gestures, experiments.gestures_runs) ----------------------------
gestures_app = typer.Typer(no_args_is_help=True, help="Hand gestures: dataset, classifier, attributions.")
app.add_typer(gestures_app, name="gestures")


@gestures_app.command("dataset")
@run_command
def gestures_dataset(
    count: int = typer.Option(20000, help="Frames to render (spread over subjects and the 10 gestures)."),
    out: Path = typer.Option(Path("runs/gestures-data"), help="Folder; writes OUT/leapGestRecog/..."),
    subjects: int = typer.Option(10, help="Synthetic subjects (anny phenotypes)."),
    seed: int = typer.Option(0, help="Seed of subjects and every frame's variation."),
) -> None:
    """Render the synthetic Leap-Motion-like gesture set (anny's hand, infrared look); resumable."""
    from .data.gestures import synthesize_gestures

    synthesize_gestures(out, count, seed, subjects, echo=typer.echo)


@gestures_app.command("train")
@run_command
def gestures_train(
    data: Path = typer.Argument(..., help="A leapGestRecog folder (the real set or 'gestures dataset')."),
    epochs: int = typer.Option(5, help="Most epochs; stops once validation accuracy > --target."),
    batch_size: int = typer.Option(64, help="Images per step."),
    lr: float = typer.Option(1e-3, help="Adam learning rate."),
    held_out: int = typer.Option(None, help="Subject number kept out of training, for the test accuracy."),
    target: float = typer.Option(0.99, help="Stop when validation accuracy exceeds this."),
    max_images: int = typer.Option(None, help="Use at most this many frames (random subset)."),
    val_every: int = typer.Option(0, help="Also validate every N steps inside an epoch (0: at its end)."),
    seed: int = typer.Option(0, help="Seed of the split, initialisation and batches."),
    out: Path = typer.Option(Path("runs/gestures"), help="Run folder (rerun resumes)."),
) -> None:
    """Train the thesis's gesture CNN (9:1 split), with checkpoints and a confusion matrix."""
    from .experiments.gestures_runs import train_gestures

    if not 0 < target <= 1:
        fail(f"--target must lie in (0, 1], got {target}")
    if val_every < 0:
        fail(f"--val-every must be >= 0 steps, got {val_every}")
    m = train_gestures(data, out, epochs, batch_size, lr, 0.1, held_out, seed, target, max_images,
                       val_every, echo=typer.echo)
    typer.echo(f"validation accuracy {m['val_accuracy']:.4f}, held-out {m['test_accuracy']:.4f}; "
               f"wrote {out}/")


@gestures_app.command("explain")
@run_command
def gestures_explain(
    run: Path = typer.Argument(..., help="A 'gestures train' run folder."),
    steps: int = typer.Option(32, help="Integrated-gradients steps."),
    out: Path = typer.Option(None, help="Run folder to write (default RUN/explain)."),
) -> None:
    """Gradient x input and integrated gradients at the start and end of training, one image per class."""
    from .experiments.gestures_runs import explain_gestures

    path = explain_gestures(run, out, steps)
    typer.echo(f"wrote {path}")
