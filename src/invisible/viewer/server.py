"""Serve a run folder as a page: ``invisible view RUN_DIR`` and :func:`serve_run`.

The page shows whatever the run holds under the artifact convention of :mod:`invisible.viewer.artifacts`
(meshes with saliency, vertex colours or textures, a camera rig with per-view metrics, 2D panels, frame
sequences, metrics and config). Files that break the convention are skipped and listed in a note at the
top of the side panel; the Reload button re-reads the folder (for a run still being written).
"""

from __future__ import annotations

import time
from pathlib import Path

from ._errors import ArtifactError
from .artifacts import RunContents, check_run_dir, load_run
from .scene import ViewerScene

MAX_PANELS = 48
"""At most this many 2D panels from ``figures/`` (sorted by path) go to the page; a note says how many."""


class RunViewer:
    """A run folder shown on a :class:`ViewerScene`.

    Args:
        run_dir: the run folder (see :mod:`invisible.runs`).
        host: address to listen on; loopback unless ``allow_remote``.
        port: TCP port (0: a free one; a busy one moves to the next free one).
        allow_remote: allow a non-loopback ``host`` (warns).

    Raises:
        NotARunFolderError: ``run_dir`` is missing or not a run folder.
        ViewerError: a non-loopback ``host`` without ``allow_remote``.
    """

    def __init__(self, run_dir: str | Path, host: str = "127.0.0.1", port: int = 8080,
                 allow_remote: bool = False) -> None:
        self.root = check_run_dir(run_dir)
        self.scene = ViewerScene(host, port, title=f"invisible · {self.root.name}", allow_remote=allow_remote)
        self._reload = self.scene.server.gui.add_button("Reload run", order=-1,
                                                        hint="Read the run folder again.")
        self._reload.on_click(lambda _e: self.reload())
        self.contents = self.reload()

    @property
    def url(self) -> str:
        """The page's address."""
        return self.scene.url

    def reload(self) -> RunContents:
        """Read the run folder again and rebuild the page from it."""
        contents = load_run(self.root)
        notes = list(contents.problems)
        scene = self.scene
        scene.clear()
        for mesh in contents.meshes:
            scene.set_mesh(mesh)
        if contents.cameras is not None:
            scene.set_cameras(contents.cameras)
        if len(contents.panels) > MAX_PANELS:
            notes.append(f"showing the first {MAX_PANELS} of {len(contents.panels)} figures (sorted by path)")
        for name, path in contents.panels[:MAX_PANELS]:
            try:
                scene.set_panel(name, path)
            except ArtifactError as exc:
                notes.append(f"skipped {path.relative_to(self.root)}: {exc}")
        for name, frames in contents.sequences.items():
            scene.set_sequence(name, frames)
        scene.set_metrics(contents.metrics)
        scene.set_config(contents.config)
        if not (contents.meshes or contents.cameras or contents.panels or contents.sequences):
            notes.append("nothing to show yet: no artifacts/mesh*.npz, artifacts/cameras.json, figures/*.png "
                         "or artifacts/frames/ (see invisible.viewer for the convention)")
        scene.set_notes(notes)
        self.contents = contents
        return contents

    def serve_forever(self) -> None:
        """Block until Ctrl-C (KeyboardInterrupt), then stop the server."""
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        """Stop the server."""
        self.scene.stop()


def serve_run(run_dir: str | Path, host: str = "127.0.0.1", port: int = 8080, allow_remote: bool = False,
              block: bool = True) -> RunViewer:
    """Serve ``run_dir`` as a page; with ``block`` (the CLI), serve until Ctrl-C, then stop.

    Returns:
        The :class:`RunViewer` (already stopped when ``block``).
    """
    viewer = RunViewer(run_dir, host, port, allow_remote)
    if block:
        viewer.serve_forever()
    return viewer
