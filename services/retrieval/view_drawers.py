"""ViewDrawers for view refinement (services.retrieval.view_refinement): who draws the new views.

The retrieval service asks the render service (RenderViews, all models at once); `cloudsketch
search --index` and the evaluation draw in-process from the meshes the index's catalog names, with
the renderer plugin the index was drawn with (its camera_params; else the one the render service
would use). Both draw as the index build did: the index's cameras and line mode.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from services.core.camera import Camera

from .index import SketchIndex
from .view_refinement import DrawingUnavailable


class LocalDrawer:
    """Renders the index's own models (CatalogEntry.source) with a local renderer; keeps a few meshes."""

    def __init__(self, index: SketchIndex, renderer=None, meshes_kept: int = 8):
        self.index = index
        self.line_mode = index.camera_params.get("line_mode", "contours+creases")
        self._renderer, self._own = renderer, renderer is None
        self._meshes: OrderedDict = OrderedDict()
        self._kept = meshes_kept

    def _mesh(self, model_id: str):
        from services.core.formats import load_mesh
        from services.core.geometry import normalize_mesh

        if model_id not in self._meshes:
            source = self.index.model(model_id).source
            try:
                self._meshes[model_id] = normalize_mesh(load_mesh(source))[0]
            except (OSError, ValueError) as exc:
                raise DrawingUnavailable(f"cannot read {model_id}'s mesh {source}: {exc}") from exc
            while len(self._meshes) > self._kept:
                self._meshes.popitem(last=False)
        self._meshes.move_to_end(model_id)
        return self._meshes[model_id]

    def __call__(self, requests: Sequence[tuple[str, Sequence[Camera]]]) -> list[list[np.ndarray]]:
        from services.render.line_drawing import line_drawing

        if self._renderer is None:  # the index's renderer, with the render service's GL platform (its config)
            from services.core import plugins
            from services.render.renderer import Renderer
            from services.render.server import load_config

            cfg = load_config()
            name = self.index.camera_params.get("renderer", cfg.renderer)
            self._renderer = plugins.load_class(plugins.RENDERERS, name, Renderer)(platform=cfg.platform)
        return [
            [line_drawing(self._renderer.render(self._mesh(model_id), cam), self.line_mode) for cam in cameras]
            for model_id, cameras in requests
        ]

    def close(self) -> None:
        if self._own and self._renderer is not None:
            self._renderer.close()
            self._renderer = None
