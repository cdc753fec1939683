"""``invisible reproduce chapter3|chapter4|chapter5|all --scale quick|paper``: the thesis's experiments.

Each experiment is a :class:`~invisible.experiments.stages.Stage`, an ordinary ``invisible`` command writing
its run folder ``OUT/<stage>`` (see :mod:`invisible.experiments.stages` for skipping, failures and
resume). ``paper`` uses the thesis's settings as the issues quote them (:mod:`invisible.experiments.thesis`);
``quick`` shrinks counts and steps so a chapter runs in a few minutes on a 2-core CPU. After the stages:

- ``OUT/summary/`` (a run folder): ``metrics.json`` (every stage's status and seconds, the comparison
  rows), ``metrics.csv`` (the comparison), ``comparison.md``;
- ``OUT/report.html``: the comparison table (thesis beside ours) and every stage's run folder.

Changing ``--scale`` on an existing ``OUT`` is refused (the summary's config names the key).
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from .._checks import InvisibleError, check_choice
from ..runs import RunFolder, atomic_write_text
from .stages import Stage, StageResult, is_done, run_folders, run_stages
from .thesis import BY_KEY, ThesisResult

CHAPTERS = ("chapter3", "chapter4", "chapter5")
POSTER_VARIANTS = ("all", "same_distance", "same_rotation", "same_distance_rotation")
TSHIRT_LOSSES = ("l2", "l2_laplacian", "kl")
GEOMETRY_L1 = {"unregularised": 0.0, "l1-1e-5": 1e-5, "l1-1e-4": 1e-4}
"""Stage suffix -> L1 weight of the displacements in mm (thesis 5.2: unregularised, 1e-5, 1e-4)."""


@dataclass(frozen=True)
class Scale:
    """Counts and steps of every experiment (the settings that differ between ``quick`` and ``paper``).

    Everything else (losses, learning rates, budgets, metrics) is each command's default, which follows the
    thesis where the issues state it.
    """

    name: str
    # chapter 3: gestures (thesis ch. 3, appendix A.1)
    gesture_frames: int
    """Synthetic leapGestRecog frames (the real set has 20,000)."""
    gesture_epochs: int
    """Most training epochs (thesis: about 5 to pass 99% validation accuracy)."""
    gesture_ig_steps: int
    # chapter 4: 2D noise (thesis 4.1-4.3) and the poster (4.4)
    people: int
    """Rendered people for the universal attacks (thesis: 4000 images)."""
    people_size: str
    attack_steps: int
    """IGSM iterations of the single-image and masked attacks (thesis: 100)."""
    universal_steps: int | None
    """Optimiser steps of the universal attacks; None = one epoch (thesis: one epoch, batch 16)."""
    universal_batch: int
    poster_scenes: int
    """Scenes per poster dataset (issue #7: 2000)."""
    poster_spp: int
    poster_steps: int
    poster_batch: int
    poster_crop: str
    # chapter 5: 3D (thesis 5.1-5.4)
    tshirt_samples: int
    """Dressed-people samples (issue #8: >= 2000)."""
    tshirt_size: str
    """Render size (thesis: 512x512)."""
    tshirt_epochs: int
    """Adam epochs (thesis: 3)."""
    tshirt_texture: int
    tshirt_frames: int
    """Frames of the running video and the transfer sequences (issue #8: >= 30)."""
    tshirt_radial: bool
    """Radial analysis (12 azimuths x 6 elevations)."""
    tshirt_max_test: int | None
    geometry_steps: int
    geometry_size: str
    saliency_views: int
    """Cameras of the 3D saliency (thesis: 36)."""
    render_size: str
    """Render size of the 3D saliency and body-parameter views."""
    body_views: int


QUICK = Scale(
    name="quick",
    gesture_frames=500, gesture_epochs=4, gesture_ig_steps=8,
    people=24, people_size="368x432", attack_steps=20, universal_steps=12, universal_batch=4,
    poster_scenes=10, poster_spp=4, poster_steps=4, poster_batch=2, poster_crop="224x160",
    tshirt_samples=30, tshirt_size="128x128", tshirt_epochs=1, tshirt_texture=64, tshirt_frames=4,
    tshirt_radial=False, tshirt_max_test=6,
    geometry_steps=8, geometry_size="128x128", saliency_views=6, render_size="128x128", body_views=2,
)
"""A few minutes per chapter on a 2-core CPU: every code path, none of the numbers."""

PAPER = Scale(
    name="paper",
    gesture_frames=20000, gesture_epochs=5, gesture_ig_steps=32,
    people=4000, people_size="368x432", attack_steps=100, universal_steps=None, universal_batch=16,
    poster_scenes=2000, poster_spp=64, poster_steps=1350, poster_batch=4, poster_crop="224x160",
    tshirt_samples=2000, tshirt_size="512x512", tshirt_epochs=3, tshirt_texture=512, tshirt_frames=30,
    tshirt_radial=True, tshirt_max_test=None,
    geometry_steps=100, geometry_size="192x192", saliency_views=36, render_size="256x256", body_views=4,
)
"""The thesis's settings: about two days of CPU here, dominated by the poster study (~28 CPU-h, issue #7)
and the three 2000-sample T-shirt runs."""

SCALES = {s.name: s for s in (QUICK, PAPER)}


class ReproduceError(InvisibleError, ValueError):
    """Bad arguments to ``invisible reproduce``."""


# --- the stages --------------------------------------------------------------------------------------
def chapter3(sc: Scale) -> list[Stage]:
    """Hand gestures: the synthetic leapGestRecog set, the thesis's CNN, attributions start vs end."""
    return [
        Stage("gestures-data", f"render {sc.gesture_frames} synthetic gesture frames (anny's hand)",
              lambda o: ["gestures", "dataset", "--count", str(sc.gesture_frames), "--out",
                         str(o / "gestures-data")]),
        Stage("gestures-train", "train the gesture CNN (9:1 split, subject 9 held out)",
              lambda o: ["gestures", "train", str(o / "gestures-data"), "--epochs", str(sc.gesture_epochs),
                         "--held-out", "9", "--out", str(o / "gestures-train")], needs=("gestures-data",)),
        Stage("gestures-explain", "gradient x input and integrated gradients, start vs end of training",
              lambda o: ["gestures", "explain", str(o / "gestures-train"), "--steps",
                         str(sc.gesture_ig_steps), "--out", str(o / "gestures-explain")],
              needs=("gestures-train",)),
    ]


def _inputs(out: Path) -> None:
    """Write the chapter-4 inputs: the astronaut and its mirror image (single-image targeted attack), and a
    rendered person with its T-shirt mask and its mirror image (masked and universal targeted attacks)."""
    import json as _json

    import torch
    from skimage import data as skdata

    from ..data.images import load_image, save_image

    people = out / "people"
    split = _json.loads((people / "split.json").read_text())
    first = f"{split['test'][0]:05d}.png"
    run = RunFolder(out / "inputs", {"command": "reproduce inputs", "people": str(people), "person": first})
    astronaut = torch.from_numpy(skdata.astronaut().copy()).permute(2, 0, 1).float()
    person = load_image(people / "images" / first)
    for name, img in (("astronaut", astronaut), ("person", person)):
        save_image(img, run.artifacts / f"{name}.png")
        save_image(img.flip(-1), run.artifacts / f"{name}_mirrored.png")
    mask = load_image(people / "masks" / first)
    save_image(mask, run.artifacts / "person_mask.png")  # a black/white PNG: the values survive exactly
    run.write_json("metrics.json", {"person": first, "mask_fraction": float((mask[0] > 127).float().mean())})


def chapter4(sc: Scale) -> list[Stage]:
    """2D noise (single, masked, universal targeted, invisibility, robustness, attribution) and the poster."""
    a = lambda o, name: str(o / "inputs" / "artifacts" / name)  # noqa: E731
    steps = ["--steps", str(sc.attack_steps)]
    length = ["--epochs", "1"] if sc.universal_steps is None else ["--steps", str(sc.universal_steps)]
    universal = [*length, "--batch-size", str(sc.universal_batch), "--eps", "16", "--size", sc.people_size]
    stages = [
        Stage("people", f"render {sc.people} dressed people (training data of the universal attacks)",
              lambda o: ["dataset", "people", "--count", str(sc.people), "--size", sc.people_size,
                         "--out", str(o / "people")]),
        Stage("inputs", "the astronaut, a rendered person, their mirror images and the T-shirt mask",
              run=_inputs, needs=("people",)),
        Stage("single", "single-image targeted attack (IGSM, astronaut -> its mirrored pose)",
              lambda o: ["attack", "single", a(o, "astronaut.png"), "--target-image",
                         a(o, "astronaut_mirrored.png"), *steps, "--out", str(o / "single")],
              needs=("inputs",)),
        Stage("masked", "masked targeted attack (changes only on the T-shirt)",
              lambda o: ["attack", "masked", a(o, "person.png"), "--mask", a(o, "person_mask.png"),
                         "--target-image", a(o, "person_mirrored.png"), *steps, "--out", str(o / "masked")],
              needs=("inputs",)),
        Stage("universal", "universal targeted noise on the rendered people (L_inf 16/255)",
              lambda o: ["attack", "universal", "--rendered", str(o / "people"), "--target-image",
                         a(o, "person_mirrored.png"), *universal, "--out", str(o / "universal")],
              needs=("people", "inputs")),
        Stage("invisible", "universal invisibility noise on the rendered people (L_inf 16/255)",
              lambda o: ["attack", "invisible", "--rendered", str(o / "people"), *universal,
                         "--out", str(o / "invisible")], needs=("people",)),
        Stage("robustness", "scale, rotation and translation sweeps of the invisibility pattern",
              lambda o: ["evaluate", "universal", str(o / "invisible"), "--sweep", "--out",
                         str(o / "robustness")], needs=("invisible",)),
        Stage("robustness-targeted", "the same sweeps of the universal targeted pattern",
              lambda o: ["evaluate", "universal", str(o / "universal"), "--sweep", "--out",
                         str(o / "robustness-targeted")], needs=("universal",)),
        Stage("attribution-under-attack", "the nose's saliency with and without the invisibility pattern",
              lambda o: ["evaluate", "universal", str(o / "invisible"), "--no-sweep", "--explain", "Nose",
                         "--out", str(o / "attribution-under-attack")], needs=("invisible",)),
    ]
    for v in POSTER_VARIANTS:
        stages.append(Stage(
            f"poster-data/{v}", f"render {sc.poster_scenes} poster scenes ({v}, Mitsuba 3)",
            lambda o, v=v: ["dataset", "poster", "--variant", v, "--count", str(sc.poster_scenes),
                            "--spp", str(sc.poster_spp), "--out", str(o / "poster-data" / v)]))
    stages.append(Stage(
        "poster-study", "the 16 poster runs (4 datasets x 2 interpolations x 2 losses) and their report",
        lambda o: ["attack", "poster-study", "--datasets", str(o / "poster-data"),
                   "--steps", str(sc.poster_steps), "--batch-size", str(sc.poster_batch),
                   "--train-crop", sc.poster_crop,
                   "--out", str(o / "poster-study")],
        needs=tuple(f"poster-data/{v}" for v in POSTER_VARIANTS)))
    return stages


def chapter5(sc: Scale) -> list[Stage]:
    """The T-shirt (3 losses + evaluation), the geometry attack, 3D saliency, body-parameter attribution."""
    stages = []
    max_test = [] if sc.tshirt_max_test is None else ["--max-test", str(sc.tshirt_max_test)]
    for loss in TSHIRT_LOSSES:
        stages.append(Stage(
            f"tshirt-{loss}", f"adversarial T-shirt texture, {loss} loss",
            lambda o, loss=loss: ["attack", "tshirt", "--loss", loss, "--samples", str(sc.tshirt_samples),
                                  "--size", sc.tshirt_size, "--epochs", str(sc.tshirt_epochs),
                                  "--texture-size", str(sc.tshirt_texture), "--dataset", str(o / "dressed"),
                                  "--out", str(o / f"tshirt-{loss}")]))
        stages.append(Stage(
            f"tshirt-{loss}-eval", f"evaluate the {loss} texture (controls, transfer, video)",
            lambda o, loss=loss: ["evaluate", "tshirt", str(o / f"tshirt-{loss}"), "--frames",
                                  str(sc.tshirt_frames), "--radial" if sc.tshirt_radial else "--no-radial",
                                  *max_test, "--out", str(o / f"tshirt-{loss}-eval")],
            needs=(f"tshirt-{loss}",)))
    for suffix, l1 in GEOMETRY_L1.items():
        stages.append(Stage(
            f"geometry-{suffix}", f"T-shirt vertex displacements, L1 weight {l1:g}",
            lambda o, suffix=suffix, l1=l1: ["attack", "geometry", "--l1", f"{l1:g}", "--steps",
                                             str(sc.geometry_steps), "--size", sc.geometry_size,
                                             "--out", str(o / f"geometry-{suffix}")]))
    stages += [
        Stage("saliency3d-rwrist", f"3D vertex saliency of the right wrist over {sc.saliency_views} views",
              lambda o: ["explain3d", "vertices", "--joint", "RWrist", "--views", str(sc.saliency_views),
                         "--average", "both", "--size", sc.render_size,
                         "--out", str(o / "saliency3d-rwrist")]),
        Stage("body-params-rwrist", "attribution of the right wrist to anny's pose parameters",
              lambda o: ["explain3d", "body-params", "--joint", "RWrist", "--views", str(sc.body_views),
                         "--size", sc.render_size, "--out", str(o / "body-params-rwrist")]),
    ]
    return stages


BUILDERS: dict[str, Callable[[Scale], list[Stage]]] = {
    "chapter3": chapter3, "chapter4": chapter4, "chapter5": chapter5}


def parse_chapters(text: str) -> tuple[str, ...]:
    """``chapter3`` | ``chapter4`` | ``chapter5`` | ``all`` (or a comma-separated list) -> chapter names."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if names == ["all"]:
        return CHAPTERS
    for n in names:
        check_choice(n, (*CHAPTERS, "all"), "chapter")
    if not names or "all" in names:
        raise ReproduceError(f"chapter {text!r}: give chapter3, chapter4, chapter5 or all")
    return tuple(c for c in CHAPTERS if c in names)


def scale_named(name: str) -> Scale:
    check_choice(name, tuple(SCALES), "scale")
    return SCALES[name]


def stages_for(chapters: Sequence[str], scale: Scale) -> list[Stage]:
    """Every stage of ``chapters`` at ``scale``, in order."""
    return [st for c in chapters for st in BUILDERS[c](scale)]


# --- our numbers beside the thesis's -------------------------------------------------------------------
@dataclass(frozen=True)
class Comparison:
    """Where our measurement for a thesis result lives: ``file`` in stage ``stage``, read by ``ours``."""

    key: str
    """A :data:`invisible.experiments.thesis.RESULTS` key."""
    stage: str
    ours: Callable[[Any], str]
    """Loaded JSON -> our number(s) as short text."""
    file: str = "metrics.json"


def _get(d: Any, path: str) -> Any:
    for part in path.split("."):
        d = d[part]
    return d


def _num(v: Any, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return f"{v}"


def _range(r: Any) -> str:
    return "none (fails at the identity)" if r is None else f"{r[0]:g} to {r[1]:g}"


def _fooled(m: dict) -> str:
    a = m["metrics"]
    return (f"joint ratio {_num(a['joint_ratio']['mean'])}, {_num(a['joints_attacked']['mean'], 1)} of "
            f"{_num(a['joints_clean']['mean'], 1)} joints left; displacement mean "
            f"{_num(m['displacement']['mean_mm'], 1)} mm, max {_num(m['displacement']['max_mm'], 1)} mm")


def _tshirt(m: dict, condition: str = "texture") -> str:
    c = m["conditions"]
    return (f"total-fail {_num(c[condition]['total_fail']['mean'])}, distance (gt) "
            f"{_num(c[condition]['distance_gt']['mean'])}; random texture "
            f"{_num(c['random']['total_fail']['mean'])}, plain {_num(c['plain']['total_fail']['mean'])} "
            f"({m['test_samples']} test samples)")


def _poster_all(r: dict) -> str:
    on_all = [s for s in r["setups"] if s["variant"] == "all"]
    best = min(r["setups"], key=lambda s: s["joint_ratio_mean"])
    return (f"{r['fully_suppressed_setups']} of {r['count']} ({sum(s['all_suppressed'] for s in on_all)} on "
            f"`all`); best mean joint ratio {_num(best['joint_ratio_mean'], 3)} ({best['setup']})")


def _parameters(_: Any) -> str:
    from ..models.gestures import GestureNet

    return f"{sum(p.numel() for p in GestureNet().parameters()):,}"


def _top_bones(rows: list[dict], key: str = "bone", k: int = 3) -> str:
    return ", ".join(str(r[key]) for r in rows[:k])


COMPARISONS: tuple[Comparison, ...] = (
    Comparison("gestures.parameters", "gestures-train", _parameters),
    Comparison("gestures.val_accuracy", "gestures-train",
               lambda m: f"{_num(m['val_accuracy'], 4)} after {m['epochs_run']} epochs "
                         f"({m['train_images']} training frames)"),
    Comparison("gestures.held_out", "gestures-train",
               lambda m: f"{_num(m['test_accuracy'], 4)} on {m['test_images']} frames of subject 9"),
    Comparison("gestures.attribution", "gestures-explain",
               lambda m: "true-class probability {:.2f} -> {:.2f}; IG completeness gap {:.3f} (end)".format(
                   sum(m["start_true_class_probability"]) / len(m["start_true_class_probability"]),
                   sum(m["end_true_class_probability"]) / len(m["end_true_class_probability"]),
                   m["ig_completeness_gap_end"])),
    Comparison("single.target", "single",
               lambda m: f"target pose on {_num(m['summary']['target_match']['mean'])} of images; "
                         f"{_num(m['summary']['target_distance']['mean'])} of target joints within "
                         f"{m['target_radius']:g} px ({m['attack']['steps']} steps)"),
    Comparison("masked.target", "masked",
               lambda m: f"{_num(m['summary']['target_distance']['mean'])} of target joints within "
                         f"{m['target_radius']:g} px; target pose on "
                         f"{_num(m['summary']['target_match']['mean'])}"),
    Comparison("universal.target", "universal",
               lambda m: f"target pose on {_num(m['summary']['target_match']['mean'])} of "
                         f"{m['test_images']} held-out images ({m['train_images']} training)"),
    Comparison("invisible.total_fail", "invisible",
               lambda m: f"total-fail {_num(m['summary']['total_fail']['mean'])}, joint ratio "
                         f"{_num(m['summary']['joint_ratio']['mean'])} on {m['test_images']} held-out images "
                         f"({m['train_images']} training, L_inf {_num(m['attack']['linf'], 0)}/255)"),
    Comparison("robustness.scale", "robustness",
               lambda m: f"invisibility survives {_range(m['robustness']['scale']['surviving_range'])}"),
    Comparison("robustness.rotation", "robustness",
               lambda m: f"invisibility survives {_range(m['robustness']['rotation']['surviving_range'])}"),
    Comparison("robustness.scale", "robustness-targeted",
               lambda m: f"target pose survives {_range(m['robustness']['scale']['surviving_range'])}"),
    Comparison("robustness.rotation", "robustness-targeted",
               lambda m: f"target pose survives {_range(m['robustness']['rotation']['surviving_range'])}"),
    Comparison("attribution_attack.shift", "attribution-under-attack",
               lambda m: f"saliency mass near the joint: clean "
                         f"{_num(m['attribution']['saliency_near_joint_clean'])}, attacked "
                         f"{_num(m['attribution']['saliency_near_joint_attacked'])}; on the pattern's "
                         f"support: clean {_num(m['attribution']['saliency_on_pattern_clean'])}, attacked "
                         f"{_num(m['attribution']['saliency_on_pattern_attacked'])}"),
    Comparison("poster.full_suppression", "poster-study", _poster_all, file="report/report.json"),
    Comparison("tshirt.kl.total_fail", "tshirt-kl-eval", _tshirt),
    Comparison("tshirt.kl.distance", "tshirt-kl-eval",
               lambda m: f"distance (gt) {_num(m['conditions']['texture']['distance_gt']['mean'])}, "
                         f"(clean detection) {_num(m['conditions']['texture']['distance_clean']['mean'])}"),
    Comparison("tshirt.l2.total_fail", "tshirt-l2-eval", _tshirt),
    Comparison("tshirt.l2_laplacian.total_fail", "tshirt-l2_laplacian-eval", _tshirt),
    Comparison("geometry.unregularised", "geometry-unregularised", _fooled),
    Comparison("geometry.l1_1e-5", "geometry-l1-1e-5", _fooled),
    Comparison("geometry.l1_1e-4", "geometry-l1-1e-4", _fooled),
    Comparison("saliency3d.rwrist", "saliency3d-rwrist",
               lambda m: f"{m['views_used']}/{m['views']} views; top bones (mean |grad|): "
                         + ", ".join(f"{b['bone']} {b['share']:.0%}"
                                     for b in m["top_bones"].get("vertices_mean_mag", [])[:3])),
    Comparison("body_params.rwrist", "body-params-rwrist",
               lambda m: f"{m['views_used']}/{m['views']} views; top bones: "
                         + _top_bones(m["top_bones_saliency"])),
)
"""Our measurement for each thesis result (a result may have several, e.g. two patterns' robustness)."""


def comparison_rows(out: Path, stages: Sequence[str] | None = None) -> list[dict]:
    """One row per comparison whose stage is in ``stages`` (default: all): the thesis's result and ours.

    ``ours`` is ``"not run"`` when the stage's file is missing and ``"unreadable: ..."`` when it lacks a key.
    """
    rows = []
    for c in COMPARISONS:
        if stages is not None and c.stage not in stages:
            continue
        t: ThesisResult = BY_KEY[c.key]
        path = Path(out) / c.stage / c.file
        if not path.is_file():
            ours = "not run"
        else:
            try:
                ours = c.ours(json.loads(path.read_text()))
            except (KeyError, IndexError, TypeError, ValueError, ZeroDivisionError) as exc:
                ours = f"unreadable: {type(exc).__name__} {exc}"
        rows.append({"chapter": t.chapter, "experiment": t.experiment, "quantity": t.quantity,
                     "thesis": t.statement, "target": t.target, "ours": ours, "stage": c.stage,
                     "source": t.source})
    return rows


def comparison_markdown(rows: Sequence[dict]) -> str:
    """The comparison as a Markdown table."""
    def cell(v: Any) -> str:
        return str(v).replace("|", "\\|")

    lines = ["| experiment | quantity | thesis | issue target | ours | stage |", "|---|---|---|---|---|---|"]
    lines += [f"| {cell(r['experiment'])} | {cell(r['quantity'])} | {cell(r['thesis'])} "
              f"({cell(r['source'])}) | {cell(r['target'] or '—')} | {cell(r['ours'])} | {cell(r['stage'])} |"
              for r in rows]
    return "\n".join(lines) + "\n"


def comparison_html(rows: Sequence[dict], results: Sequence[StageResult] = (), figures: Sequence[Path] = (),
                    root: Path | None = None) -> str:
    """The comparison, the stages' status and extra ``figures`` (PNGs under ``root`` that belong to no run
    folder, e.g. the poster study's report) as HTML for the report's first section."""
    from .report import figure_html

    e = html.escape
    cols = ("experiment", "quantity", "thesis", "issue target", "ours", "stage")
    head = "".join(f"<th>{h}</th>" for h in cols)
    body = "".join(
        f"<tr><td>{e(r['experiment'])}</td><td>{e(r['quantity'])}</td><td>{e(r['thesis'])} "
        f"<small>({e(r['source'])})</small></td><td>{e(r['target'] or '—')}</td><td>{e(r['ours'])}</td>"
        f"<td>{e(r['stage'])}</td></tr>" for r in rows)
    parts = ["<style>.comparison td,.comparison th{text-align:left;vertical-align:top}</style>",
             "<h2>Thesis vs ours</h2>", f'<table class="comparison"><tr>{head}</tr>{body}</table>']
    if results:
        srows = "".join(f"<tr><td>{e(r.name)}</td><td>{e(r.status)}</td><td>{r.seconds:.0f}</td>"
                        f"<td>{e(r.error)}</td></tr>" for r in results)
        parts.append("<h2>Stages</h2><table><tr><th>stage</th><th>status</th><th>seconds</th><th>error</th>"
                     f"</tr>{srows}</table>")
    if figures:
        parts.append("<h2>Study figures</h2>"
                     + "".join(figure_html(Path(f), Path(root or ".")) for f in figures))
    return "\n".join(parts)


# --- the command -------------------------------------------------------------------------------------
def run_reproduce(chapters: Sequence[str], scale: Scale, out: Path,
                  echo: Callable[[str], None] = print) -> dict:
    """Run the stages of ``chapters`` at ``scale`` into ``out``, then the summary and the report.

    Returns the summary's ``metrics.json`` content (``stages``: status rows; ``comparison``: rows;
    ``failed``: names of the stages that failed or were blocked).
    """
    from .report import build_report

    out = Path(out)
    settings = {f.name: getattr(scale, f.name) for f in fields(scale)}
    summary = RunFolder(out / "summary", {"command": "reproduce", "scale": scale.name, "settings": settings},
                        resume_ignore=("settings",))  # another --scale in the same OUT is refused
    stages = stages_for(chapters, scale)
    summary.log(f"chapters {', '.join(chapters)}: {len(stages)} stages")
    results = run_stages(stages, out, echo)
    # the summary and the report cover every stage finished in OUT, also those of earlier invocations
    ran = {st.name for st in stages}
    earlier = [st for st in stages_for(CHAPTERS, scale) if st.name not in ran and is_done(st, out)]
    results += [StageResult(st.name, "skipped", error="not requested now; done earlier",
                            folder=str(out / st.name)) for st in earlier]
    shown = ran | {st.name for st in earlier}
    stages = [st for st in stages_for(CHAPTERS, scale) if st.name in shown]
    names = [st.name for st in stages]
    order = {n: i for i, n in enumerate(names)}
    results.sort(key=lambda r: order[r.name])
    rows = comparison_rows(out, names)
    failed = [r.name for r in results if r.status in ("failed", "blocked")]
    metrics = {"scale": scale.name, "chapters": list(chapters), "stages": [r.as_dict() for r in results],
               "failed": failed, "comparison": rows}
    summary.write_json("metrics.json", metrics)
    summary.write_csv("metrics.csv", rows)
    atomic_write_text(summary.root / "comparison.md", comparison_markdown(rows))
    summary.log(f"done: {len(failed)} of {len(stages)} stages failed or blocked")
    study = out / "poster-study"  # a folder of 16 run folders plus report/, not one run
    runs = [r for r in run_folders(stages, out) if r != study]
    extra: list[Path] = []
    if "poster-study" in names:
        runs += sorted(p.parent for p in study.glob("*/config.yaml"))
        extra = sorted((study / "report").glob("*.png"))
    build_report(runs or [summary.root], out / "report.html", title=f"invisible reproduce ({scale.name})",
                 intro_html=comparison_html(rows, results, extra, out))
    return metrics


__all__ = [
    "BUILDERS", "CHAPTERS", "COMPARISONS", "PAPER", "QUICK", "SCALES", "Comparison", "ReproduceError",
    "Scale", "chapter3", "chapter4", "chapter5", "comparison_html", "comparison_markdown", "comparison_rows",
    "parse_chapters", "run_reproduce", "scale_named", "stages_for",
]
