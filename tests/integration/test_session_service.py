"""The modelling loop through the session service: real services, real Redis, real meshes."""

from __future__ import annotations

import concurrent.futures
import contextlib
import threading
import time

import grpc
import numpy as np
import pytest

from clients.cli.stack import run_stack
from clients.cli.up import stack_overrides
from clients.session_client import SessionClient
from cloudsketch.v1 import session_pb2
from services.core import convert, formats
from services.core.geometry import Normalization
from services.core.limits import Limits
from services.core.model_store import ModelStore
from services.session import rerank
from simulation.scans import make_scan, mean_distance_to_mesh
from simulation.user import TruthDrawer, edit_contours, sketch_scan, user_camera
from tests.redis_server import RedisServer
from tests.tokens import token_for

from .conftest import assert_health_and_reflection, assert_status

SHARED_REDIS = "redis://127.0.0.1:6379/0"
TARGET = "Chair/102"
ALICE = token_for("alice")


def _stack(models_dir, index_dir, redis_url, **session_kw):
    overrides = stack_overrides(models_dir, index_dir, redis_url)
    overrides["session"].update({"ttl_seconds": 600, **session_kw})  # the shared Redis forgets test sessions
    return run_stack(("render", "retrieval", "align", "session"), overrides=overrides)


@pytest.fixture(scope="module")
def stack(models_dir, index_dir):
    ns = f"test-{time.time_ns()}"
    with _stack(models_dir, index_dir, SHARED_REDIS, namespace=ns, limits=Limits(max_points=100_000)) as s:
        yield s


@pytest.fixture
def alice(stack):
    with SessionClient(stack.addresses["session"], ALICE) as c:
        yield c


@pytest.fixture(scope="module")
def scene(models_dir):
    """A sparse partial scan of TARGET and the simulated user's sketch of it."""
    mesh, _ = ModelStore(models_dir).load(TARGET)
    scan = make_scan(mesh, n_points=2000, noise=0.01, cap_fraction=0.2, seed=11)
    with TruthDrawer() as draw_truth:
        camera, _, sketch = sketch_scan(draw_truth, scan, Normalization.of(scan.points), seed=11)
    return scan, camera, sketch


def _new_session(client, scene):
    scan, camera, sketch = scene
    info = client.create(formats.export_point_cloud(scan.points, "ply"), "ply")
    first = client.submit_sketch(info.session_id, camera, png=formats.encode_png(sketch), k=10, sketch_seconds=4.2)
    return info, first


def _pick(hits, model_id=TARGET) -> int:
    """The simulated user recognises the target in the thumbnails, else takes the top hit."""
    ids = [h.hit.model_id for h in hits]
    return ids.index(model_id) if model_id in ids else 0


def test_health_and_reflection(stack, channel_to):
    assert_health_and_reflection(channel_to(stack.addresses["session"]), "cloudsketch.v1.Session")


def test_the_whole_loop(alice, scene):
    scan, camera, sketch = scene
    info, first = _new_session(alice, scene)
    assert info.cloud_points == 2000 and info.current_iteration == -1
    assert len(first.hits) == 10 and first.iteration == 0
    assert TARGET in [h.hit.model_id for h in first.hits[:5]]
    thumb = formats.load_image(first.hits[0].thumbnail.data)
    assert thumb.shape[:2] == (128, 128)

    chosen = alice.choose(info.session_id, _pick(first.hits))
    assert chosen.model_id == TARGET and chosen.fitness > 0.8 and chosen.inlier_rmse < 0.05
    for overlay in (chosen.overlay_before, chosen.overlay_after):
        assert formats.load_image(overlay.data).shape == (256, 256, 4)

    contours = alice.contours(info.session_id)
    assert contours.strokes.polylines and all(p.closed for p in contours.strokes.polylines)
    edited = edit_contours(contours, sketch, seed=3)  # erase some strokes, redraw the user's
    second = alice.submit_sketch(info.session_id, camera, png=formats.encode_png(edited))
    assert second.iteration == 1
    strokes = session_pb2.SubmitSketchRequest().strokes
    strokes.CopyFrom(contours.strokes)
    del strokes.polylines[len(strokes.polylines) // 2 :]  # the user erased half of them
    third = alice.submit_sketch(info.session_id, camera, strokes=strokes)
    alice.choose(info.session_id, _pick(third.hits))
    alice.contours(info.session_id)
    fourth = alice.submit_sketch(info.session_id, camera, reuse_contours=True)
    assert fourth.iteration == 3 and fourth.hits

    assert alice.revert(info.session_id, 0).current_iteration == 0
    listing = alice.iterations(info.session_id)
    assert len(listing.iterations) == 4 and listing.current_iteration == 0
    it0 = listing.iterations[0]
    assert it0.chosen_model_id == TARGET and it0.sketch_seconds == pytest.approx(4.2)
    assert it0.chosen_score == pytest.approx(first.hits[_pick(first.hits)].hit.score)
    assert {"search_s", "align_s"} <= set(it0.timings) and it0.has_contours

    exported = alice.export(info.session_id, "obj")
    mesh = formats.load_mesh(exported.mesh.data, "obj")
    size = 2 * Normalization.of(scan.points).scale
    assert mean_distance_to_mesh(scan.points, mesh) < 0.03 * size  # on the cloud, in its own units
    for fmt in ("ply", "glb"):
        assert formats.load_mesh(alice.export(info.session_id, fmt).mesh.data, fmt).faces.shape[0] > 0


def test_retrieval_only_session_exports_in_model_space(alice, scene, models_dir):
    _, camera, sketch = scene
    info = alice.create()
    assert info.cloud_points == 0
    hits = alice.submit_sketch(info.session_id, camera, png=formats.encode_png(sketch)).hits
    chosen = alice.choose(info.session_id, 0)
    assert np.allclose(convert.matrix_from_proto(chosen.pose), np.eye(4)) and not chosen.overlay_after.data
    exported = formats.load_mesh(alice.export(info.session_id, "ply").mesh.data, "ply")
    original = ModelStore(models_dir).load_raw(hits[0].hit.model_id)
    assert np.allclose(exported.bounds, original.bounds, atol=1e-6 * np.abs(original.bounds).max())


def test_identities_are_isolated(stack, alice, scene):
    info, _ = _new_session(alice, scene)
    with SessionClient(stack.addresses["session"], token_for("mallory")) as mallory:
        calls = [
            lambda: mallory.info(info.session_id),
            lambda: mallory.submit_sketch(info.session_id, scene[1], png=formats.encode_png(scene[2])),
            lambda: mallory.choose(info.session_id, 0),
            lambda: mallory.export(info.session_id),
            lambda: mallory.revert(info.session_id, 0),
            lambda: mallory.delete(info.session_id),
        ]
        for call in calls:
            with pytest.raises(grpc.RpcError) as e:
                call()
            assert_status(e, grpc.StatusCode.NOT_FOUND, "not found")  # as for an id that does not exist
    assert len(alice.iterations(info.session_id).iterations) == 1  # nothing changed
    from cloudsketch.v1 import session_pb2_grpc
    from services.core.client import make_channel

    with make_channel(stack.addresses["session"], token="") as ch:
        stub = session_pb2_grpc.SessionStub(ch)
        with pytest.raises(grpc.RpcError) as e:
            stub.GetSession(session_pb2.GetSessionRequest(session_id=info.session_id), timeout=5)
        assert_status(e, grpc.StatusCode.UNAUTHENTICATED, "missing token")
        with pytest.raises(grpc.RpcError) as e:
            stub.GetSession(
                session_pb2.GetSessionRequest(session_id=info.session_id),
                timeout=5,
                metadata=(("authorization", "Basic abc"),),
            )
        assert_status(e, grpc.StatusCode.UNAUTHENTICATED, "Bearer")


def test_concurrent_calls_lose_no_iteration(alice, scene):
    info, first = _new_session(alice, scene)
    png = formats.encode_png(scene[2])

    def call(i):
        for _ in range(5):  # ABORTED means "retry", as the status says
            try:
                if i % 2:
                    return alice.choose(info.session_id, i % len(first.hits), iteration=0).iteration
                return alice.submit_sketch(info.session_id, scene[1], png=png, k=3).iteration
            except grpc.RpcError as exc:
                if exc.code() != grpc.StatusCode.ABORTED:
                    raise
        raise AssertionError("still aborted after 5 tries")

    with concurrent.futures.ThreadPoolExecutor(20) as pool:
        results = list(pool.map(call, range(20)))
    listing = alice.iterations(info.session_id)
    assert len(listing.iterations) == 11  # the first + 10 concurrent sketches
    submitted = sorted(r for i, r in enumerate(results) if i % 2 == 0)
    assert submitted == list(range(1, 11))  # each got its own iteration
    assert listing.iterations[0].chosen_model_id  # a ChooseModel landed on iteration 0


def test_bad_input(alice, scene, stack):
    info, first = _new_session(alice, scene)
    cases = [
        (lambda: alice.create(b"\x00" * 30, "f32"), grpc.StatusCode.INVALID_ARGUMENT, "cloud"),
        (
            lambda: alice.create(formats.export_point_cloud(np.random.rand(100_001, 3), "f32"), "f32"),
            grpc.StatusCode.RESOURCE_EXHAUSTED,
            "100000",
        ),
        (lambda: alice.info("0" * 32), grpc.StatusCode.NOT_FOUND, "0" * 32),
        (lambda: alice.choose(info.session_id, 99), grpc.StatusCode.INVALID_ARGUMENT, "hit_index"),
        (lambda: alice.choose(info.session_id, 0, iteration=7), grpc.StatusCode.NOT_FOUND, "iteration 7"),
        (lambda: alice.contours(info.session_id), grpc.StatusCode.FAILED_PRECONDITION, "ChooseModel"),
        (lambda: alice.export(info.session_id, "stl"), grpc.StatusCode.INVALID_ARGUMENT, "format"),
        (lambda: alice.revert(info.session_id, 5), grpc.StatusCode.NOT_FOUND, "iteration 5"),
        (
            lambda: alice.submit_sketch(info.session_id, scene[1], png=b"not an image"),
            grpc.StatusCode.INVALID_ARGUMENT,
            "sketch",
        ),
        (
            lambda: alice.submit_sketch(info.session_id, scene[1], png=formats.encode_png(scene[2]), k=101),
            grpc.StatusCode.RESOURCE_EXHAUSTED,
            "k",
        ),
        (
            lambda: alice.submit_sketch(info.session_id, scene[1], reuse_contours=True),
            grpc.StatusCode.FAILED_PRECONDITION,
            "ExtractContours",
        ),
    ]
    for call, code, fragment in cases:
        with pytest.raises(grpc.RpcError) as e:
            call()
        assert_status(e, code, fragment)
    assert len(alice.iterations(info.session_id).iterations) == 1  # nothing stored was lost
    alice.delete(info.session_id)
    with pytest.raises(grpc.RpcError) as e:
        alice.info(info.session_id)
    assert_status(e, grpc.StatusCode.NOT_FOUND)


def test_session_expires_after_its_ttl(models_dir, index_dir, scene):
    ns = f"ttl-{time.time_ns()}"
    with (
        _stack(models_dir, index_dir, SHARED_REDIS, namespace=ns, ttl_seconds=1) as s,
        SessionClient(s.addresses["session"], ALICE) as client,
    ):
        info = client.create(formats.export_point_cloud(scene[0].points, "f32"), "f32")
        assert client.info(info.session_id).session_id == info.session_id
        time.sleep(2.0)
        with pytest.raises(grpc.RpcError) as e:
            client.info(info.session_id)
        assert_status(e, grpc.StatusCode.NOT_FOUND)


def test_redis_down_then_back(models_dir, index_dir, scene):
    with (
        RedisServer() as redis_server,
        _stack(models_dir, index_dir, redis_server.url) as s,
        SessionClient(s.addresses["session"], ALICE, timeout=30) as client,
    ):
        info, first = _new_session(client, scene)
        client.choose(info.session_id, 0)
        redis_server.stop()
        for call in (
            lambda: client.info(info.session_id),
            lambda: client.submit_sketch(info.session_id, scene[1], png=formats.encode_png(scene[2])),
            lambda: client.create(),
        ):
            with pytest.raises(grpc.RpcError) as e:
                call()
            assert_status(e, grpc.StatusCode.UNAVAILABLE, "unavailable")
        redis_server.start()
        listing = client.iterations(info.session_id)  # nothing stored was lost
        assert len(listing.iterations) == 1 and listing.iterations[0].chosen_model_id
        again = client.submit_sketch(info.session_id, scene[1], png=formats.encode_png(scene[2]))
        assert again.iteration == 1  # and the session goes on


def test_conflicts_beyond_the_retry_bound_are_aborted():
    """A store whose every write loses its race (a fault injected on purpose) gives ABORTED."""
    from services.session.server import SessionService, load_config
    from services.session.store import CONFLICT
    from services.session.store_memory import MemoryStateStore

    from .conftest import running

    class AlwaysRacing(MemoryStateStore):
        def _try_write(self, session_id, transform, blob):
            return CONFLICT

    service = SessionService(load_config(port=0))
    service.servicer.store = AlwaysRacing(max_update_attempts=3)
    with running(service) as address, SessionClient(address, ALICE) as client:
        info = client.create()  # create does not race
        with pytest.raises(grpc.RpcError) as e:
            client.revert(info.session_id, 0)
        assert_status(e, grpc.StatusCode.ABORTED, "concurrent updates", "retry")
        assert client.info(info.session_id).current_iteration == -1  # nothing half-written


def test_iterations_per_session_are_bounded(models_dir, index_dir, scene):
    _, camera, sketch = scene
    with (
        _stack(models_dir, index_dir, None, max_iterations=2) as s,
        SessionClient(s.addresses["session"], ALICE) as client,
    ):
        info = client.create()
        for _ in range(2):
            client.submit_sketch(info.session_id, camera, png=formats.encode_png(sketch), k=2)
        with pytest.raises(grpc.RpcError) as e:
            client.submit_sketch(info.session_id, camera, png=formats.encode_png(sketch), k=2)
        assert_status(e, grpc.StatusCode.RESOURCE_EXHAUSTED, "iterations", "2")
        assert len(client.iterations(info.session_id).iterations) == 2


def test_hits_keep_the_index_camera_not_the_thumbnail_size(alice, scene):
    _, first = _new_session(alice, scene)
    assert all(h.hit.view_camera.width == 256 for h in first.hits)
    assert formats.load_image(first.hits[0].thumbnail.data).shape[:2] == (128, 128)


def test_reranking_aligns_the_top_hits_and_orders_them_by_fused_score(alice, scene):
    scan, camera, _ = scene
    info, first = _new_session(alice, scene)  # k=10; the stack re-ranks the top 5 (the default)
    top, rest = first.hits[:5], first.hits[5:]
    assert all(h.fit_error > 0 for h in top) and all(h.fit_error == 0 and h.fused_score == 0 for h in rest)
    expected = rerank.fused_scores([h.hit.score for h in top], [h.fit_error for h in top], 0.5)
    assert [h.fused_score for h in top] == pytest.approx(expected.tolist(), rel=1e-5)
    assert [h.fused_score for h in top] == sorted((h.fused_score for h in top), reverse=True)
    assert [h.hit.score for h in rest] == sorted((h.hit.score for h in rest), reverse=True)
    assert first.hits[0].hit.model_id == TARGET  # the scan picks its own model
    fits = {h.hit.model_id: h.fit_error for h in top}
    assert fits[TARGET] == min(fits.values()) and fits[TARGET] < 0.025  # a quick fit: full ones reach < 0.02

    chosen = alice.choose(info.session_id, 0)  # the re-ranking's fits were quick: the full fit now
    # Scaled ICP recovers the scale between the model's and the partial cloud's normalisations.
    _, true_pose = user_camera(
        scan,
        Normalization(center=(info.cloud_center.x, info.cloud_center.y, info.cloud_center.z), scale=info.cloud_scale),
    )
    scale = np.cbrt(np.linalg.det(convert.matrix_from_proto(chosen.pose)[:3, :3]))
    assert scale == pytest.approx(np.cbrt(np.linalg.det(true_pose[:3, :3])), rel=0.02)


def test_quick_reranking_picks_what_full_fits_pick_and_choose_model_fits_fully(alice, models_dir, index_dir, scene):
    """Re-ranking by quick fits (the default) orders the hits as full fits do for the scene, and
    ChooseModel then places the model exactly where the full fit does (the same ICP from the same
    start); with full fits (rerank_control_points = 0) ChooseModel reuses the re-ranking's fit."""
    info, quick = _new_session(alice, scene)
    chosen_quick = alice.choose(info.session_id, 0)
    ns = f"test-fullrerank-{time.time_ns()}"
    with (
        _stack(models_dir, index_dir, SHARED_REDIS, namespace=ns, rerank_control_points=0) as s,
        SessionClient(s.addresses["session"], ALICE) as client,
    ):
        full_info, full = _new_session(client, scene)
        chosen_full = client.choose(full_info.session_id, 0)
        it0 = client.iterations(full_info.session_id).iterations[0]
    assert it0.timings["align_s"] < 0.05  # no second ICP
    assert quick.hits[0].hit.model_id == full.hits[0].hit.model_id == chosen_quick.model_id == TARGET
    for hits in (quick.hits[:5], full.hits[:5]):  # the target fits best either way
        assert min(hits, key=lambda h: h.fit_error).hit.model_id == TARGET
    # A different, quick fit ranked them (converged less far than the full one).
    assert full.hits[0].fit_error < 0.02 and quick.hits[0].fit_error not in (0.0, full.hits[0].fit_error)
    pose_quick, pose_full = (convert.matrix_from_proto(c.pose) for c in (chosen_quick, chosen_full))
    assert np.allclose(pose_quick, pose_full, atol=1e-9)
    quality = [(c.fitness, c.inlier_rmse) for c in (chosen_quick, chosen_full)]
    assert quality[0] == pytest.approx(quality[1])


def test_reranking_off_keeps_the_sketch_order_and_rigid_icp(models_dir, index_dir, scene):
    ns = f"test-norerank-{time.time_ns()}"
    with (
        _stack(models_dir, index_dir, SHARED_REDIS, namespace=ns, rerank_top=0, estimate_scale=False) as s,
        SessionClient(s.addresses["session"], ALICE) as client,
    ):
        info, first = _new_session(client, scene)
        assert all(h.fit_error == 0 and h.fused_score == 0 for h in first.hits)
        assert [h.hit.score for h in first.hits] == sorted((h.hit.score for h in first.hits), reverse=True)
        chosen = client.choose(info.session_id, _pick(first.hits))
        assert np.linalg.det(convert.matrix_from_proto(chosen.pose)[:3, :3]) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize(
    "field,value",
    [
        ("rerank_weight", 1.5),
        ("rerank_weight", -0.1),
        ("rerank_top", -1),
        ("rerank_control_points", 2),
        ("rerank_control_points", -5),
        ("rerank_iterations", 0),
        ("rerank_fit_samples", -1),
        ("rerank_fit_samples", 2_000_000),
    ],
)
def test_bad_rerank_settings_fail_at_start(field, value):
    from services.session.config import SessionConfig
    from services.session.server import SessionService

    with pytest.raises(ValueError, match=field.replace("_", " ") if field == "rerank_weight" else field):
        SessionService(SessionConfig(**{field: value}))


# --- thumbnails ----------------------------------------------------------------------------------
def thumbnail_look(png: bytes) -> tuple[float, float]:
    """(fill, contrast): the model's bounding box's longer side over the frame's, and how far the
    model's mean gray lies below the white background (0-255)."""
    gray = formats.load_image(png)
    gray = gray[..., 0] if gray.ndim == 3 else gray
    ys, xs = np.nonzero(gray < 250)
    fill = max(np.ptp(ys) + 1, np.ptp(xs) + 1) / max(gray.shape)
    return float(fill), float(255 - gray[gray < 250].mean())


def test_every_thumbnail_shows_its_model_filling_the_frame_clearly(alice, scene):
    _, first = _new_session(alice, scene)
    looks = {h.hit.model_id: thumbnail_look(h.thumbnail.data) for h in first.hits}
    print("thumbnail fill, contrast:", {m: (round(f, 2), round(c)) for m, (f, c) in looks.items()})
    assert all(fill >= 0.85 for fill, _ in looks.values()), looks
    assert all(contrast >= 110 for _, contrast in looks.values()), looks


# --- progress ------------------------------------------------------------------------------------
def _poll_progress(client, session_id: str, request_id: str, seen: list, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            p = client.progress(session_id, request_id)
            seen.append((p.state, p.stage))
        except grpc.RpcError as e:  # before the call reaches its handler
            assert e.code() == grpc.StatusCode.NOT_FOUND, e
        stop.wait(0.02)


def test_progress_follows_the_stages_and_a_resend_answers_the_stored_iteration(alice, scene):
    from services.core.camera import Camera
    from services.session.progress import plan

    scan, camera, sketch = scene
    sid = alice.create(formats.export_point_cloud(scan.points, "ply"), "ply").session_id
    seen, stop = [], threading.Event()
    poller = threading.Thread(target=_poll_progress, args=(alice, sid, "sketch-1", seen, stop))
    poller.start()
    try:
        first = alice.submit_sketch(sid, camera, png=formats.encode_png(sketch), k=10, request_id="sketch-1")
    finally:
        stop.set()
        poller.join()
    running = [stage for state, stage in seen if state == session_pb2.SubmitProgress.RUNNING and stage]
    order = plan(True)
    assert len(set(running)) >= 2, seen  # the stage changes while the one call runs ...
    assert running == sorted(running, key=order.index)  # ... in the plan's order
    done = alice.progress(sid, "sketch-1")
    assert done.state == session_pb2.SubmitProgress.STORED and done.iteration == first.iteration == 0
    assert done.stage_count == len(order) and done.elapsed_s > 0

    # Sent again (no drawing needed): the stored iteration's answer, not a second iteration.
    again = alice.submit_sketch(sid, Camera(), request_id="sketch-1")
    assert again.iteration == 0 and len(alice.iterations(sid).iterations) == 1
    assert [h.hit.model_id for h in again.hits] == [h.hit.model_id for h in first.hits]
    assert [h.thumbnail.data for h in again.hits] == [h.thumbnail.data for h in first.hits]
    assert [h.fit_error for h in again.hits] == [h.fit_error for h in first.hits]

    with pytest.raises(grpc.RpcError) as e:
        alice.progress(sid, "never-sent")
    assert_status(e, grpc.StatusCode.NOT_FOUND, "never-sent")
    with pytest.raises(grpc.RpcError) as e:
        alice.progress(sid, "no spaces")
    assert_status(e, grpc.StatusCode.INVALID_ARGUMENT, "request_id")


def test_a_cancelled_call_ends_without_an_iteration_and_says_so(alice, scene):
    scan, camera, sketch = scene
    sid = alice.create(formats.export_point_cloud(scan.points, "ply"), "ply").session_id
    request = session_pb2.SubmitSketchRequest(
        session_id=sid, camera=convert.camera_to_proto(camera), request_id="sketch-2", k=10
    )
    request.sketch.CopyFrom(convert.pb.Image(data=formats.encode_png(sketch), format="png"))
    call = alice.stub.SubmitSketch.future(request, timeout=120)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:  # until the server works on it (its first stage is recorded)
        with contextlib.suppress(grpc.RpcError):
            if alice.progress(sid, "sketch-2").state == session_pb2.SubmitProgress.RUNNING:
                break
        time.sleep(0.02)
    assert call.cancel()
    while alice.progress(sid, "sketch-2").state == session_pb2.SubmitProgress.RUNNING:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    ended = alice.progress(sid, "sketch-2")
    assert ended.state == session_pb2.SubmitProgress.ENDED and ended.detail == "cancelled"
    assert ended.iteration == -1 and len(alice.iterations(sid).iterations) == 0


def _counting_render_views(monkeypatch) -> dict:
    """RenderViews counted while it runs (the real call): {"calls", "most" at once, "now"}."""
    from services.render.server import RenderServicer

    real, lock, seen = RenderServicer.RenderViews, threading.Lock(), {"calls": 0, "most": 0, "now": 0}

    def counted(self, request, context):
        with lock:
            seen["calls"] += 1
            seen["now"] += 1
            seen["most"] = max(seen["most"], seen["now"])
        try:
            time.sleep(0.05)  # long enough that calls sent together overlap
            return real(self, request, context)
        finally:
            with lock:
                seen["now"] -= 1

    monkeypatch.setattr(RenderServicer, "RenderViews", counted)
    return seen


def test_one_sketchs_thumbnails_hold_at_most_two_render_calls_at_once(models_dir, index_dir, scene, monkeypatch):
    """Ten thumbnails rendered all at once would take every render slot other users' calls need.
    (A thumbnail side other than the index build's: every thumbnail is rendered.)"""
    from services.session.server import THUMBNAILS_IN_FLIGHT

    seen = _counting_render_views(monkeypatch)
    ns = f"test-{time.time_ns()}"
    with _stack(models_dir, index_dir, SHARED_REDIS, namespace=ns, thumbnail_size=96) as s:
        with SessionClient(s.addresses["session"], ALICE) as client:
            info, first = _new_session(client, scene)
            assert len(first.hits) == 10 and all(h.thumbnail.data for h in first.hits)
            assert formats.load_image(first.hits[0].thumbnail.data).shape[:2] == (96, 96)
            client.delete(info.session_id)
    assert seen["most"] == THUMBNAILS_IN_FLIGHT == 2


def test_thumbnails_of_database_views_come_from_the_index_not_the_renderer(models_dir, index_dir, scene, monkeypatch):
    """The index build made every database view's thumbnail: a sketch renders only its refinement's
    rings and the thumbnails of hits that refinement moved to a view it drew."""
    from services.retrieval.index import SketchIndex
    from services.retrieval.records import Hit

    index = SketchIndex.load(index_dir)
    seen = _counting_render_views(monkeypatch)
    ns = f"test-{time.time_ns()}"
    with _stack(models_dir, index_dir, SHARED_REDIS, namespace=ns) as s:  # its own render cache: empty
        with SessionClient(s.addresses["session"], ALICE) as client:
            info, first = _new_session(client, scene)
            client.delete(info.session_id)
    stored = [
        index.thumbnail(
            Hit(
                h.hit.model_id,
                h.hit.category,
                0.0,
                h.hit.view_index,
                tuple(convert.vec3_from_proto(h.hit.view_direction)),
            )
        )
        for h in first.hits
    ]
    at_views = [png is not None for png in stored]
    assert len(first.hits) == 10 and sum(at_views) >= 5, at_views  # most hits are at database views
    assert all(png == h.thumbnail.data for png, h in zip(stored, first.hits, strict=True) if png is not None)
    rings = seen["calls"] - at_views.count(False)  # the rest: one RenderViews per refined model
    assert 1 <= rings <= 4, (seen["calls"], at_views)
