"""``invisible gestures train|explain``: the thesis's chapter 3 (a gesture classifier and its attributions).

Training writes a run folder: ``checkpoints/epoch_NNN.pt`` (model + optimiser, epoch 0 = the untrained
network, so attributions "at the start of training" use the same seed), ``checkpoints/best.pt`` (the
epoch with the highest validation accuracy), ``artifacts/model.safetensors`` (the best-validation
weights, which the final metrics and ``gestures explain`` use), ``figures/confusion.png`` (validation,
and held-out subject when given), ``metrics.json`` / ``metrics.csv`` (per epoch: loss, train and
validation accuracy, seconds). A rerun on the same folder resumes after the last finished epoch.
"""

from __future__ import annotations

import io
import os
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from ..data.gestures import GESTURES, index_gestures, load_gestures, split_by_subject
from ..models.gestures import GestureNet
from ..runs import RunFolder, atomic_write_bytes


def _save_ckpt(path: Path, model, opt, epoch: int) -> None:
    buf = io.BytesIO()
    torch.save({"epoch": epoch, "model": model.state_dict(), "optimizer": opt.state_dict()}, buf)
    atomic_write_bytes(path, buf.getvalue())


def _accuracy(model, x: torch.Tensor, y: torch.Tensor, batch: int = 256) -> tuple[float, torch.Tensor]:
    """(accuracy, (10, 10) confusion counts rows = true, columns = predicted)."""
    conf = torch.zeros(len(GESTURES), len(GESTURES), dtype=torch.long)
    if len(x) == 0:
        return float("nan"), conf
    model.eval()
    with torch.no_grad():
        pred = torch.cat([model(x[i:i + batch]).argmax(1) for i in range(0, len(x), batch)])
    conf.index_put_((y, pred), torch.ones_like(y), accumulate=True)
    return float((pred == y).float().mean()), conf


def confusion_figure(confs: dict[str, torch.Tensor], path: Path) -> Path:
    """One confusion-matrix panel per split (rows true gesture, columns predicted), written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..viz.attribution import _save_figure

    fig, axes = plt.subplots(1, len(confs), figsize=(5.2 * len(confs), 4.8), squeeze=False)
    for ax, (name, c) in zip(axes[0], confs.items(), strict=True):
        ax.imshow(c.numpy(), cmap="Blues")
        for (i, j), v in np.ndenumerate(c.numpy()):
            if v:
                ax.text(j, i, str(v), ha="center", va="center", fontsize=6)
        ax.set_xticks(range(len(GESTURES)), GESTURES, rotation=60, fontsize=7)
        ax.set_yticks(range(len(GESTURES)), GESTURES, fontsize=7)
        acc = c.diag().sum().item() / max(1, c.sum().item())
        ax.set_title(f"{name}: accuracy {acc:.4f}")
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
    fig.tight_layout()
    out = _save_figure(fig, path)
    plt.close(fig)
    return out


def train_gestures(data: Path, out: Path, epochs: int = 5, batch_size: int = 64, lr: float = 1e-3,
                   val_fraction: float = 0.1, held_out: int | None = None, seed: int = 0,
                   target_accuracy: float = 0.99, max_images: int | None = None, val_every: int = 0,
                   echo=print) -> dict:
    """Train :class:`GestureNet` on a gesture tree; stops early once validation accuracy exceeds
    ``target_accuracy``: at an epoch's end, or every ``val_every`` steps inside an epoch when > 0 (the
    epoch is then recorded as partial, with its step count). Returns the metrics dict (also in
    metrics.json)."""
    config = {"command": "gestures train", "data": str(data), "epochs": epochs, "batch_size": batch_size,
              "lr": lr, "val_fraction": val_fraction, "held_out": held_out, "seed": seed,
              "target_accuracy": target_accuracy, "max_images": max_images, "val_every": val_every,
              "optimizer": "adam"}
    index = index_gestures(data)
    config["frames"] = len(index)  # a grown or shrunk tree must not silently resume this run
    run = RunFolder(out, config, resume_ignore=("epochs",))
    torch.manual_seed(seed)
    keep = torch.arange(len(index))
    if max_images is not None and max_images < len(index):
        keep = torch.randperm(len(index), generator=torch.Generator().manual_seed(seed))[:max_images]
    images = load_gestures(index) if max_images is None else torch.stack(
        [load_gestures_one(index, int(i)) for i in keep])
    labels, subjects = index.labels[keep], index.subjects[keep]
    tr, va, te = split_by_subject(subjects, val_fraction, held_out, seed)
    model = GestureNet().to(memory_format=torch.channels_last)  # ~1.5x faster convolutions on the CPU
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    ckpts = sorted(run.checkpoints.glob("epoch_*.pt"))
    history: list[dict] = []
    start = 0
    if ckpts:
        state = torch.load(ckpts[-1], weights_only=True)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start = state["epoch"]
        prev = run.root / "metrics.json"
        if prev.is_file():
            import json

            history = json.loads(prev.read_text()).get("epochs", [])[:start]
        run.log(f"resumed after epoch {start}")
    else:
        _save_ckpt(run.checkpoints / "epoch_000.pt", model, opt, 0)
    gen = torch.Generator().manual_seed(seed + start)
    val_acc = history[-1]["val_accuracy"] if history else 0.0
    best_path = run.checkpoints / "best.pt"
    best_acc = max((r["val_accuracy"] for r in history), default=-1.0)
    for epoch in range(start + 1, epochs + 1):
        if history and val_acc > target_accuracy:
            break
        model.train()
        t0 = time.perf_counter()
        perm = tr[torch.randperm(len(tr), generator=gen)]
        total, correct, loss_sum = 0, 0, 0.0
        bar = tqdm(range(0, len(perm), batch_size), desc=f"epoch {epoch}/{epochs}", unit="batch",
                   disable=os.environ.get("INVISIBLE_NO_PROGRESS") == "1")
        steps, partial = 0, False
        for i in bar:
            idx = perm[i:i + batch_size]
            logits = model(images[idx].contiguous(memory_format=torch.channels_last))
            loss = F.cross_entropy(logits, labels[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            loss_sum += float(loss.detach()) * len(idx)
            correct += int((logits.argmax(1) == labels[idx]).sum())
            total += len(idx)
            bar.set_postfix(loss=f"{loss_sum / total:.3f}", acc=f"{correct / total:.3f}")
            steps += 1
            if val_every and steps % val_every == 0 and i + batch_size < len(perm):
                val_acc, _ = _accuracy(model, images[va], labels[va])
                model.train()
                run.log(f"epoch {epoch} step {steps}: val {val_acc:.4f}")
                if val_acc > target_accuracy:
                    partial = True
                    break
        if not partial:
            val_acc, _ = _accuracy(model, images[va], labels[va])
        row = {"epoch": epoch, "loss": loss_sum / total, "train_accuracy": correct / total,
               "val_accuracy": val_acc, "seconds": time.perf_counter() - t0, "steps": steps,
               "partial": partial}
        history.append(row)
        _save_ckpt(run.checkpoints / f"epoch_{epoch:03d}.pt", model, opt, epoch)
        if val_acc > best_acc:
            best_acc = val_acc
            _save_ckpt(best_path, model, opt, epoch)
        run.log(f"epoch {epoch}: loss {row['loss']:.4f} train {row['train_accuracy']:.4f} val {val_acc:.4f}")
        echo(f"epoch {epoch}: loss {row['loss']:.4f}, train accuracy {row['train_accuracy']:.4f}, "
             f"validation accuracy {val_acc:.4f} ({row['seconds']:.0f} s)")
    final_val_acc = val_acc
    best_epoch = history[-1]["epoch"] if history else 0
    if best_path.is_file():  # report (and ship) the best-validation epoch, not the last one
        state = torch.load(best_path, weights_only=True)
        model.load_state_dict(state["model"])
        best_epoch = state["epoch"]
    val_acc, val_conf = _accuracy(model, images[va], labels[va])
    confs = {"validation": val_conf}
    test_acc = float("nan")
    if len(te):
        test_acc, confs[f"held-out subject {held_out:02d}"] = _accuracy(model, images[te], labels[te])
    confusion_figure(confs, run.figures / "confusion.png")
    from safetensors.torch import save

    weights = {k: v.contiguous() for k, v in model.state_dict().items()}  # safetensors wants contiguous
    atomic_write_bytes(run.artifacts / "model.safetensors", save(weights))
    metrics = {"epochs_run": len(history), "best_epoch": best_epoch, "val_accuracy": val_acc,
               "final_epoch_val_accuracy": final_val_acc, "test_accuracy": test_acc,
               "train_images": len(tr), "val_images": len(va), "test_images": len(te),
               "train_seconds": sum(r["seconds"] for r in history), "epochs": history}
    run.write_json("metrics.json", metrics)
    run.write_csv("metrics.csv", history or [{"epoch": 0}])
    return metrics


def load_gestures_one(index, i: int) -> torch.Tensor:
    from ..data.gestures import load_gesture_image

    return load_gesture_image(index.paths[i])


def explain_gestures(run: Path, out: Path | None = None, ig_steps: int = 32, seed: int = 0) -> Path:
    """Gradient x input and integrated gradients (black baseline) of the true class, for one validation
    image per gesture, with the untrained (epoch 0) and the final network, in one figure like the thesis's
    figure 3.2 (red positive, blue negative). Writes ``figures/attributions.png`` and the arrays."""

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from captum.attr import InputXGradient, IntegratedGradients

    from .._checks import InvisibleError
    from ..viz.attribution import _save_figure, overlay_rgba

    run = Path(run)
    ckpts = sorted((run / "checkpoints").glob("epoch_*.pt"))
    cfg_path = run / "config.yaml"
    if not cfg_path.is_file() or len(ckpts) < 2:
        raise InvisibleError(f"{run}: not a finished 'gestures train' run (needs config.yaml and "
                             "checkpoints epoch_000.pt plus at least one trained epoch)")
    import yaml

    cfg = yaml.safe_load(cfg_path.read_text())
    index = index_gestures(cfg["data"])
    picks = []
    gen = torch.Generator().manual_seed(seed)
    for c in range(len(GESTURES)):
        idx = torch.nonzero(index.labels == c).flatten()
        if len(idx):
            picks.append(int(idx[torch.randint(len(idx), (1,), generator=gen)]))
    x = torch.stack([load_gestures_one(index, i) for i in picks])
    y = index.labels[picks]
    out_run = RunFolder(out or run / "explain",
                        {"command": "gestures explain", "run": str(run), "ig_steps": ig_steps,
                         "seed": seed})
    results = {}
    end = run / "checkpoints" / "best.pt"
    for name, ck in (("start", ckpts[0]), ("end", end if end.is_file() else ckpts[-1])):
        model = GestureNet()
        model.load_state_dict(torch.load(ck, weights_only=True)["model"])
        model.eval()
        with torch.no_grad():
            prob = F.softmax(model(x), 1)[torch.arange(len(y)), y]
        gi = InputXGradient(model).attribute(x.clone().requires_grad_(True), target=y).detach()
        ig, delta = IntegratedGradients(model).attribute(x, baselines=x * 0, target=y, n_steps=ig_steps,
                                                          return_convergence_delta=True)
        results[name] = {"grad_input": gi, "integrated_gradients": ig.detach(), "prob": prob,
                         "ig_gap": delta.abs().max().item()}
        out_run.save_npy(f"{name}_grad_input.npy", gi.numpy())
        out_run.save_npy(f"{name}_integrated_gradients.npy", ig.detach().numpy())
    cols = 1 + 4
    fig, axes = plt.subplots(len(picks), cols, figsize=(2.0 * cols, 2.0 * len(picks)), squeeze=False)
    titles = ["input", "start: grad×input", "start: IG", "end: grad×input", "end: IG"]
    for r in range(len(picks)):
        axes[r, 0].imshow(x[r, 0].numpy(), cmap="gray", vmin=0, vmax=255)
        axes[r, 0].set_ylabel(GESTURES[int(y[r])], fontsize=8)
        for k, (stage, meth) in enumerate([("start", "grad_input"), ("start", "integrated_gradients"),
                                           ("end", "grad_input"), ("end", "integrated_gradients")], 1):
            heat = results[stage][meth][r, 0].numpy()
            axes[r, k].imshow(x[r, 0].numpy(), cmap="gray", vmin=0, vmax=255, alpha=0.35)
            axes[r, k].imshow(overlay_rgba(heat, signed=True))
            if meth == "grad_input":
                axes[r, k].set_title(f"p={float(results[stage]['prob'][r]):.2f}", fontsize=7)
    for k in range(cols):
        axes[0, k].set_title(titles[k] + ("\n" + axes[0, k].get_title() if axes[0, k].get_title() else ""),
                             fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path = _save_figure(fig, out_run.figures / "attributions.png")
    plt.close(fig)
    out_run.write_json("metrics.json", {
        "images": [str(index.paths[i]) for i in picks],
        "start_true_class_probability": [float(v) for v in results["start"]["prob"]],
        "end_true_class_probability": [float(v) for v in results["end"]["prob"]],
        "ig_completeness_gap_start": results["start"]["ig_gap"],
        "ig_completeness_gap_end": results["end"]["ig_gap"],
    })
    return path
