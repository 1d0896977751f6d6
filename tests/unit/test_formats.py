"""Mesh, point-cloud and image I/O: round trips, bad input naming file and problem, limits."""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import pytest
import trimesh
from PIL import Image, ImageFile

from services.core import formats
from services.core.formats import (
    encode_png,
    export_mesh,
    export_point_cloud,
    load_image,
    load_mesh,
    load_point_cloud,
    registry,
)
from services.core.limits import InvalidInput, LimitExceeded, Limits, check

MESH_FORMATS = ("off", "obj", "ply", "stl", "glb")
CLOUD_FORMATS = ("ply", "pcd", "xyz", "f32")


@pytest.fixture
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=2)


@pytest.fixture
def cloud() -> np.ndarray:
    rng = np.random.default_rng(0)
    return rng.normal(size=(500, 3)) * 10 + [1000, -20, 3]


@pytest.fixture
def restore_registry(monkeypatch):
    """Let a test register formats without leaking them into other tests."""
    for table in ("_LOADERS", "_EXPORTERS", "_ALIASES"):
        monkeypatch.setattr(registry, table, {k: dict(v) for k, v in getattr(registry, table).items()})
    monkeypatch.setattr(registry, "_MAGIC", {k: list(v) for k, v in registry._MAGIC.items()})


def png_bytes(array: np.ndarray, fmt: str = "PNG", **save) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(array).save(buf, format=fmt, **save)
    return buf.getvalue()


def png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def png_header(width: int, height: int) -> bytes:
    """A PNG of a signature, an IHDR and a few bytes of IDAT: Pillow opens it, decoding it would fail."""
    ihdr = png_chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
    return b"\x89PNG\r\n\x1a\n" + ihdr + png_chunk(b"IDAT", zlib.compress(b"\0" * 64)) + png_chunk(b"IEND", b"")


# --- limits ----------------------------------------------------------------------------------
def test_limit_exceeded_names_field_and_limit():
    with pytest.raises(LimitExceeded) as info:
        check("cloud points", 11, 10, "max_points")
    exc = info.value
    assert (exc.name, exc.value, exc.limit) == ("cloud points", 11, 10)
    assert "cloud points" in str(exc) and "10" in str(exc) and "max_points" in str(exc)
    check("cloud points", 10, 10)  # at the limit is fine


def test_limits_defaults_are_safe_and_validated():
    limits = Limits()
    assert limits.max_message_bytes >= 64 * 1024 * 1024 > 4 * 1024 * 1024
    assert limits.max_points == 2_000_000 and limits.max_k == 100
    with pytest.raises(ValueError, match="max_points"):
        Limits(max_points=0)


def test_invalid_input_is_a_value_error_naming_source():
    exc = InvalidInput("scan.ply", "truncated")
    assert isinstance(exc, ValueError) and str(exc) == "scan.ply: truncated"


# --- meshes ----------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", MESH_FORMATS)
def test_mesh_round_trip(sphere, fmt):
    mesh = load_mesh(export_mesh(sphere, fmt), fmt=fmt)
    assert len(mesh.vertices) == len(sphere.vertices)
    assert len(mesh.faces) == len(sphere.faces)
    assert mesh.volume == pytest.approx(sphere.volume, rel=1e-5)  # STL stores float32


@pytest.mark.parametrize("fmt", MESH_FORMATS)
def test_mesh_from_path_uses_extension(tmp_path, sphere, fmt):
    path = tmp_path / f"ball.{fmt.upper()}"
    path.write_bytes(export_mesh(sphere, fmt))
    assert len(load_mesh(path).faces) == len(sphere.faces)
    assert len(load_mesh(str(path)).faces) == len(sphere.faces)


def test_mesh_format_sniffed_when_name_says_nothing(sphere):
    assert len(load_mesh(export_mesh(sphere, "off"), name="request.mesh").faces) == len(sphere.faces)
    with pytest.raises(InvalidInput, match="request.mesh: cannot tell the mesh format"):
        load_mesh(export_mesh(sphere, "stl"), name="request.mesh")


def test_mesh_scene_is_concatenated():
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(), node_name="a")
    scene.add_geometry(
        trimesh.creation.box(), node_name="b", transform=trimesh.transformations.translation_matrix([5, 0, 0])
    )
    mesh = load_mesh(scene.export(file_type="glb"), fmt="glb")
    assert len(mesh.faces) == 24 and len(mesh.vertices) == 16
    assert mesh.bounds[1][0] == pytest.approx(5.5)  # the instance transform is applied


def test_mesh_polygons_are_triangulated():
    off = b"OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n"
    mesh = load_mesh(off, fmt="off")
    assert mesh.faces.shape == (2, 3)


def test_unknown_mesh_format_lists_known(sphere):
    with pytest.raises(InvalidInput) as info:
        load_mesh(b"whatever", fmt="3ds", name="car.3ds")
    msg = str(info.value)
    assert "car.3ds" in msg and "'3ds'" in msg and all(f in msg for f in MESH_FORMATS)
    with pytest.raises(InvalidInput, match="unknown mesh output format 'dae'"):
        export_mesh(sphere, "dae")


@pytest.mark.parametrize("fmt", MESH_FORMATS)
def test_mesh_empty_and_truncated_name_file_and_problem(sphere, fmt):
    data = export_mesh(sphere, fmt)
    for bad in (b"", data[: len(data) // 3], data[:12], b"\x00\x01garbage\xff" * 5):
        with pytest.raises(InvalidInput) as info:
            load_mesh(bad, fmt=fmt, name=f"chair.{fmt}")
        assert str(info.value).startswith(f"chair.{fmt}: ")
        assert any(w in str(info.value) for w in ("not a valid", "no triangles", "outside"))


def test_mesh_nan_vertices_rejected():
    off = b"OFF\n3 1 0\n0 0 0\nnan 0 0\n0 1 0\n3 0 1 2\n"
    with pytest.raises(InvalidInput, match=r"bad\.off: 1 of 3 vertices have NaN"):
        load_mesh(off, fmt="off", name="bad.off")


def test_mesh_face_index_out_of_range_rejected():
    obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 9\n"
    with pytest.raises(InvalidInput, match="bad.obj"):
        load_mesh(obj, fmt="obj", name="bad.obj")


def test_mesh_faces_limit(sphere):
    with pytest.raises(LimitExceeded) as info:
        load_mesh(export_mesh(sphere, "ply"), fmt="ply", name="big.ply", limits=Limits(max_mesh_faces=100))
    assert info.value.value == len(sphere.faces) and info.value.limit == 100
    assert "big.ply faces" in str(info.value) and "max_mesh_faces" in str(info.value)


def test_missing_mesh_file_is_invalid_input(tmp_path):
    with pytest.raises(InvalidInput, match="cannot read file"):
        load_mesh(tmp_path / "nope.off")


# --- point clouds ----------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", CLOUD_FORMATS)
def test_cloud_round_trip(cloud, fmt, tmp_path):
    data = export_point_cloud(cloud, fmt)
    tol = 1e-3 if fmt in ("f32", "pcd") else 1e-9  # float32 formats
    points = load_point_cloud(data, fmt=fmt)
    assert points.shape == cloud.shape and points.dtype == np.float64
    np.testing.assert_allclose(points, cloud, atol=tol)
    path = tmp_path / f"scan.{fmt}"
    path.write_bytes(data)
    np.testing.assert_allclose(load_point_cloud(path), cloud, atol=tol)


@pytest.mark.parametrize("fmt", ["ply", "pcd", "xyz"])
def test_cloud_exports_read_by_open3d(cloud, fmt, tmp_path):
    o3d = pytest.importorskip("open3d")
    path = tmp_path / f"scan.{fmt}"
    path.write_bytes(export_point_cloud(cloud, fmt))
    np.testing.assert_allclose(np.asarray(o3d.io.read_point_cloud(str(path)).points), cloud, atol=1e-3)


@pytest.mark.parametrize("ascii_, compressed", [(True, False), (False, False), (False, True)])
def test_cloud_reads_open3d_pcd(cloud, tmp_path, ascii_, compressed):
    o3d = pytest.importorskip("open3d")
    path = tmp_path / "scan.pcd"
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
    o3d.io.write_point_cloud(str(path), pc, write_ascii=ascii_, compressed=compressed)
    np.testing.assert_allclose(load_point_cloud(path), cloud, atol=1e-3)


def test_pcd_with_extra_and_padding_fields():
    rng = np.random.default_rng(1)
    rec = np.zeros(10, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("_", "u1", (4,)), ("rgb", "<f4")])
    xyz = rng.random((10, 3)).astype(np.float32)
    rec["x"], rec["y"], rec["z"] = xyz.T
    header = (
        b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z _ rgb\nSIZE 4 4 4 1 4\nTYPE F F F U F\n"
        b"COUNT 1 1 1 4 1\nWIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA binary\n"
    )
    np.testing.assert_allclose(load_point_cloud(header + rec.tobytes(), fmt="pcd"), xyz)


def test_xyz_text_variants():
    text = b"# x y z\r\n1,2,3\r\n\r\n4 5 6 255 0 0\n  7\t8\t9  # trailing comment\n"
    np.testing.assert_array_equal(load_point_cloud(text, fmt="xyz"), [[1, 2, 3], [4, 5, 6], [7, 8, 9]])


def test_mesh_ply_works_as_cloud(sphere):
    points = load_point_cloud(export_mesh(sphere, "ply"), fmt="ply")
    np.testing.assert_allclose(points, sphere.vertices, atol=1e-6)


@pytest.mark.parametrize("fmt", CLOUD_FORMATS)
def test_cloud_empty_rejected(fmt):
    with pytest.raises(InvalidInput, match=f"scan.{fmt}: "):
        load_point_cloud(b"", fmt=fmt, name=f"scan.{fmt}")
    if fmt == "ply":  # Open3D writes no PLY of no points
        with pytest.raises(InvalidInput, match="export_point_cloud: no points to write"):
            export_point_cloud(np.empty((0, 3)), fmt)
        return
    with pytest.raises(InvalidInput, match="no points"):
        load_point_cloud(export_point_cloud(np.empty((0, 3)), fmt), fmt=fmt, name="empty")


@pytest.mark.parametrize("fmt", ["ply", "pcd", "f32"])
def test_cloud_truncated_rejected(cloud, fmt):
    data = export_point_cloud(cloud, fmt)
    with pytest.raises(InvalidInput) as info:
        load_point_cloud(data[: len(data) // 2 + 1], fmt=fmt, name=f"scan.{fmt}")
    assert str(info.value).startswith(f"scan.{fmt}: ")


def test_ascii_ply_truncated_rejected(sphere):
    data = sphere.export(file_type="ply", encoding="ascii")
    cut = data[: len(data) - 200]  # loses the last faces: trimesh alone would pad with zeros
    assert len(load_mesh(data, fmt="ply").faces) == len(sphere.faces)
    for load in (load_mesh, load_point_cloud):
        with pytest.raises(InvalidInput, match="ball.ply: truncated PLY"):
            load(cut, fmt="ply", name="ball.ply")


def test_pcd_ascii_truncated_rejected(cloud):
    body = b"".join(f"{x} {y} {z}\n".encode() for x, y, z in cloud[:5])
    header = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 9\nDATA ascii\n"
    with pytest.raises(InvalidInput, match="scan.pcd: truncated PCD: header declares 9 points, data holds 5"):
        load_point_cloud(header + body, fmt="pcd", name="scan.pcd")


@pytest.mark.parametrize(
    "bad, problem",
    [
        (b"1 2 3\n4 5\n", "not rows of x y z"),
        (b"1 2 3\na b c\n", "not rows of x y z"),
        (b"1 2 3\n\xff\xfe 1 2\n", "not a text file"),
    ],
)
def test_xyz_garbled_rejected(bad, problem):
    with pytest.raises(InvalidInput, match=f"scan.xyz: {problem}"):
        load_point_cloud(bad, fmt="xyz", name="scan.xyz")


def test_f32_length_must_be_whole_triplets():
    with pytest.raises(InvalidInput, match="scan.f32: 13 bytes is not a whole number"):
        load_point_cloud(b"\0" * 13, fmt="f32", name="scan.f32")


def compressed_pcd(points: np.ndarray) -> tuple[bytes, int]:
    """A binary_compressed PCD written by pypcd4, and the offset of its two block sizes."""
    from pypcd4 import Encoding, PointCloud

    buf = io.BytesIO()
    PointCloud.from_xyz_points(points.astype(np.float32)).save(buf, encoding=Encoding.BINARY_COMPRESSED)
    data = buf.getvalue()
    return data, data.index(b"DATA binary_compressed\n") + len(b"DATA binary_compressed\n")


def test_pcd_compressed_block_sizes_checked_before_allocating(monkeypatch):
    grid = np.indices((10, 10, 5)).reshape(3, -1).T * 0.25  # compressible: pypcd4 writes random data uncompressed
    data, at = compressed_pcd(grid)
    np.testing.assert_allclose(load_point_cloud(data, fmt="pcd"), grid)
    packed, unpacked = struct.unpack_from("<II", data, at)
    assert unpacked == 500 * 12
    import lzf

    monkeypatch.setattr(lzf, "decompress", lambda *a: pytest.fail("decompressed"))
    bomb = data[:at] + struct.pack("<II", packed, 2**32 - 1) + data[at + 8 :]
    with pytest.raises(InvalidInput, match="scan.pcd: corrupt PCD binary_compressed data: 4294967295 bytes declared"):
        load_point_cloud(bomb, fmt="pcd", name="scan.pcd")
    overlong = data[:at] + struct.pack("<II", packed + 100, unpacked) + data[at + 8 :]
    with pytest.raises(InvalidInput, match="scan.pcd: truncated PCD binary_compressed data"):
        load_point_cloud(overlong, fmt="pcd", name="scan.pcd")
    dense = data[:at] + struct.pack("<II", 10, unpacked) + data[at + 8 :]
    with pytest.raises(InvalidInput, match="10 bytes cannot expand to 6000"):
        load_point_cloud(dense, fmt="pcd", name="scan.pcd")


def test_pcd_cut_at_a_record_is_not_a_smaller_cloud(cloud):
    data = export_point_cloud(cloud, "pcd")
    with pytest.raises(InvalidInput, match="scan.pcd: truncated PCD: header declares 500 points, data holds 499"):
        load_point_cloud(data[:-12], fmt="pcd", name="scan.pcd")


def test_pcd_fields_and_types_of_unequal_length_rejected():
    header = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n"
    with pytest.raises(InvalidInput, match="scan.pcd: bad PCD header"):
        load_point_cloud(header + b"\0" * 12, fmt="pcd", name="scan.pcd")


@pytest.mark.parametrize("count", [b"1 1 100000000", b"1 x 1"])
def test_pcd_record_of_absurd_width_rejected_before_parsing(count):
    """A COUNT of 10**8 would have pypcd4 name 10**8 record elements (minutes, gigabytes)."""
    header = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT " + count
    header += b"\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA binary\n"
    with pytest.raises(InvalidInput, match="scan.pcd: bad PCD header"):
        load_point_cloud(header + b"\0" * 12, fmt="pcd", name="scan.pcd")


def test_obj_with_a_vertex_of_two_coordinates_rejected():
    """Found by the loaders' fuzzing: one short "v" line made trimesh return 2-D vertices."""
    obj = b"v 0 0 0\nv 1 0\nv 0 1 0\nv 1 1 0\nf 1 3 4\n"
    with pytest.raises(InvalidInput, match="part.obj: vertices are not x y z triples"):
        load_mesh(obj, fmt="obj", name="part.obj")


def test_pcd_garbage_rejected():
    with pytest.raises(InvalidInput, match="scan.pcd: not a PCD file"):
        load_point_cloud(b"\x00" * 100, fmt="pcd", name="scan.pcd")
    with pytest.raises(InvalidInput, match="scan.pcd: bad PCD header"):
        load_point_cloud(
            b"FIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary\n" + b"\0" * 12, fmt="pcd", name="scan.pcd"
        )


@pytest.mark.parametrize("fmt", CLOUD_FORMATS)
def test_cloud_nan_rows_counted(cloud, fmt):
    bad = cloud.copy()
    bad[[3, 7], 1] = np.nan
    bad[9, 0] = np.inf
    with pytest.raises(InvalidInput, match=f"scan.{fmt}: 3 of 500 points have NaN or infinite"):
        load_point_cloud(export_point_cloud(bad, fmt), fmt=fmt, name=f"scan.{fmt}")
    assert load_point_cloud(export_point_cloud(bad, fmt), fmt=fmt, drop_nonfinite=True).shape == (497, 3)


@pytest.mark.parametrize("fmt", CLOUD_FORMATS)
def test_cloud_points_limit(cloud, fmt):
    with pytest.raises(LimitExceeded) as info:
        load_point_cloud(export_point_cloud(cloud, fmt), fmt=fmt, name="scan", limits=Limits(max_points=499))
    assert (info.value.value, info.value.limit) == (500, 499)
    assert "scan points" in str(info.value) and "max_points" in str(info.value)


def test_pcd_points_limit_checked_from_header():
    header = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1000000000\nDATA binary\n"
    with pytest.raises(LimitExceeded):  # not "truncated": nothing past the header is read
        load_point_cloud(header, fmt="pcd")


def test_unknown_cloud_format():
    with pytest.raises(InvalidInput, match=r"unknown point cloud input format 'rcp' \(known: ply, pcd"):
        load_point_cloud(b"...", fmt="rcp", name="scan.rcp")


def test_register_adds_a_format_in_one_line(restore_registry, cloud):
    formats.register(formats.POINT_CLOUD, "npy", lambda data, name, limits: np.load(io.BytesIO(data)))
    buf = io.BytesIO()
    np.save(buf, cloud)
    np.testing.assert_array_equal(load_point_cloud(buf.getvalue(), name="scan.npy"), cloud)
    assert "npy" in formats.formats(formats.POINT_CLOUD)


def test_registered_loader_output_is_still_checked(restore_registry):
    formats.register(formats.POINT_CLOUD, "nan", lambda data, name, limits: np.full((2, 3), np.nan))
    with pytest.raises(InvalidInput, match="2 of 2 points"):
        load_point_cloud(b"", fmt="nan")


# --- images ----------------------------------------------------------------------------------
@pytest.fixture
def rgb() -> np.ndarray:
    rng = np.random.default_rng(2)
    return rng.integers(0, 256, size=(30, 40, 3), dtype=np.uint8)


@pytest.mark.parametrize("channels", [None, 3, 4])
def test_png_round_trip(rgb, channels):
    arr = {None: rgb[..., 0], 3: rgb, 4: np.dstack([rgb, rgb[..., :1]])}[channels]
    np.testing.assert_array_equal(load_image(encode_png(arr)), arr)


def test_encode_png_bool_and_bad_input():
    mask = np.eye(5, dtype=bool)
    np.testing.assert_array_equal(load_image(encode_png(mask)), mask.astype(np.uint8) * 255)
    with pytest.raises(InvalidInput, match="dtype"):
        encode_png(np.zeros((4, 4), np.float32))
    with pytest.raises(InvalidInput, match="shape"):
        encode_png(np.zeros((4, 4, 2), np.uint8))


def test_jpeg_loads():
    yy, xx = np.mgrid[0:30, 0:40]
    smooth = np.dstack([xx * 6, yy * 8, np.full_like(xx, 128)]).astype(np.uint8)  # JPEG-friendly
    img = load_image(png_bytes(smooth, "JPEG", quality=95), name="sketch.jpg")
    assert img.shape == smooth.shape and img.dtype == np.uint8
    assert np.abs(img.astype(int) - smooth).mean() < 3  # lossy
    assert load_image(png_bytes(smooth[..., 0], "JPEG")).shape == (30, 40)


def test_jpeg_exif_orientation_applied(rgb):
    exif = Image.Exif()
    exif[0x0112] = 6  # rotate 90 degrees on display
    assert load_image(png_bytes(rgb, "JPEG", exif=exif.tobytes())).shape == (40, 30, 3)


def test_palette_and_16_bit_png(rgb):
    pal = Image.fromarray(rgb).convert("P")
    buf = io.BytesIO()
    pal.save(buf, format="PNG")
    assert load_image(buf.getvalue()).shape == (30, 40, 3)
    deep = rgb[..., 0].astype(np.uint16) * 257
    np.testing.assert_array_equal(load_image(png_bytes(deep)), rgb[..., 0])


@pytest.mark.parametrize("fmt, label", [("GIF", "GIF"), ("BMP", "BMP"), ("TIFF", "TIFF")])
def test_other_image_formats_rejected(rgb, fmt, label, tmp_path):
    path = tmp_path / "sketch.png"  # the extension is not trusted
    path.write_bytes(png_bytes(rgb, fmt))
    with pytest.raises(InvalidInput, match=f"{label} images are not supported"):
        load_image(path)


@pytest.mark.parametrize(
    "bad, problem",
    [
        (b"", "empty image data"),
        (b"hello world, not an image", "not a PNG or JPEG image"),
        (b"\x89PNG\r\n\x1a\n\x00\x00", "no IHDR"),
        (b"\xff\xd8\xff\xe0\x00\x10JFIF", "no frame header"),
    ],
)
def test_garbled_images_rejected(bad, problem):
    with pytest.raises(InvalidInput, match=f"sketch: .*{problem}"):
        load_image(bad, name="sketch")


@pytest.mark.parametrize("fmt", ["PNG", "JPEG"])
def test_truncated_images_rejected(rgb, fmt):
    data = png_bytes(rgb, fmt)
    with pytest.raises(InvalidInput, match=f"sketch: corrupt or truncated {fmt}"):
        load_image(data[: len(data) // 2], name="sketch")


def test_image_pixel_limit_checked_before_decoding(monkeypatch):
    def no_decode(*args, **kwargs):
        raise AssertionError("the decoder must not run")

    monkeypatch.setattr(ImageFile.ImageFile, "load", no_decode)
    with pytest.raises(LimitExceeded) as info:
        load_image(png_header(100_000, 100_000), name="bomb.png")
    assert info.value.value == 10**10 and info.value.limit == Limits().max_image_pixels
    assert "bomb.png pixels" in str(info.value) and "100000x100000" in str(info.value)


def test_jpeg_pixel_limit_from_frame_header(monkeypatch, rgb):
    data = bytearray(png_bytes(rgb, "JPEG"))
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 9] = struct.pack(">HH", 60000, 60000)  # height, width
    monkeypatch.setattr(ImageFile.ImageFile, "load", lambda *a, **k: pytest.fail("decoded"))
    with pytest.raises(LimitExceeded, match="60000x60000"):
        load_image(bytes(data))


def test_pillow_decompression_bomb_cap_holds_above_it(monkeypatch, rgb):
    """A limit set above Pillow's own cap does not lift it: the refusal names the cap."""
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 500)  # cap 1000 pixels < 30x40
    monkeypatch.setattr(ImageFile.ImageFile, "load", lambda *a, **k: pytest.fail("decoded"))
    for data in (encode_png(rgb), png_bytes(rgb, "JPEG")):
        with pytest.raises(LimitExceeded, match="sketch pixels: 1200 exceeds the limit of 1000.*decompression-bomb"):
            load_image(data, name="sketch", limits=Limits(max_image_pixels=10**6))


@pytest.mark.parametrize("fmt, header", [("PNG", "IHDR"), ("JPEG", "frame header")])
def test_image_cut_inside_its_header_rejected(rgb, fmt, header):
    data = png_bytes(rgb, fmt)
    for cut in (9, 20, 30):
        with pytest.raises(InvalidInput, match=f"sketch: corrupt or truncated {fmt} \\(no {header}"):
            load_image(data[:cut], name="sketch")


def test_image_pixel_limit_on_a_real_image(rgb):
    with pytest.raises(LimitExceeded):
        load_image(encode_png(rgb), limits=Limits(max_image_pixels=30 * 40 - 1))
    assert load_image(encode_png(rgb), limits=Limits(max_image_pixels=30 * 40)).shape == rgb.shape
