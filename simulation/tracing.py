"""A person tracing a model's outline over the cloud: the model's contours at the canvas's camera
(the render service's ExtractContours), redrawn as short strokes of points a few pixels apart,
as a hand lifts the pen now and then. Used to drive the desktop client in its tests and in
scripts/qt_screenshots.py."""

from __future__ import annotations

import numpy as np


def traced_strokes(
    render_address: str, model_id: str, pose, camera, token: str | None = None, piece: int = 30, spacing: float = 6.0
) -> list[np.ndarray]:
    """(N, 2) float32 pixel polylines of `piece` points `spacing` px apart along the model's contours."""
    from clients.qt_client.sketch_layer import densify  # the client's own: the strokes are its kind
    from cloudsketch.v1 import common_pb2, render_pb2, render_pb2_grpc
    from services.core import convert
    from services.core.client import make_channel

    with make_channel(render_address, token=token) as ch:
        resp = render_pb2_grpc.RenderStub(ch).ExtractContours(
            render_pb2.ExtractContoursRequest(
                model=common_pb2.ModelRef(model_id=model_id),
                pose=convert.matrix_to_proto(pose),
                camera=convert.camera_to_proto(camera),
            ),
            timeout=120,
        )
    strokes = []
    for p in resp.strokes.polylines:
        dense = densify(np.asarray(p.points, np.float32).reshape(-1, 2), spacing)
        pieces = (dense[i : i + piece + 1] for i in range(0, len(dense) - 1, piece))
        strokes += [s for s in pieces if len(s) > 2]
    return strokes
