"""LAS, LAZ and E57 clouds: files written by laspy and pye57, read back; cut and garbled files,
the point limit from the header, and the refusal when the scans extra is missing."""

from __future__ import annotations

import io
import sys

import laspy
import numpy as np
import pye57
import pytest

from services.core import formats
from services.core.errors import FailedPrecondition
from services.core.limits import InvalidInput, LimitExceeded, Limits

SCAN_FORMATS = ("las", "laz", "e57")


@pytest.fixture
def cloud() -> np.ndarray:
    rng = np.random.default_rng(5)
    return rng.normal(size=(400, 3)) * 20 + [512_300.0, 5_402_100.0, 310.0]  # UTM metres


def laspy_file(points: np.ndarray, point_format: int = 3, compress: bool = False) -> bytes:
    """A LAS/LAZ as a scanner exports it: colour and GPS time fields, millimetre steps."""
    header = laspy.LasHeader(point_format=point_format, version="1.4")
    header.offsets, header.scales = points.min(axis=0), [0.001] * 3
    las = laspy.LasData(header)
    las.x, las.y, las.z = points.T
    las.intensity = np.arange(len(points)) % 65535
    buf = io.BytesIO()
    las.write(buf, do_compress=compress)
    return buf.getvalue()


def pye57_file(tmp_path, scans: list[dict]) -> bytes:
    path = tmp_path / "scan.e57"
    e57 = pye57.E57(str(path), mode="w")
    for i, scan in enumerate(scans):
        e57.write_scan_raw(scan["data"], name=f"station {i}", translation=scan.get("translation"))
    e57.close()
    return path.read_bytes()


def xyz(points: np.ndarray) -> dict:
    return {"cartesianX": points[:, 0], "cartesianY": points[:, 1], "cartesianZ": points[:, 2]}


@pytest.mark.parametrize("compress", [False, True])
def test_las_and_laz_from_laspy(cloud, compress, tmp_path):
    data = laspy_file(cloud, compress=compress)
    fmt = "laz" if compress else "las"
    np.testing.assert_allclose(formats.load_point_cloud(data, fmt=fmt), cloud, atol=6e-4)  # mm steps
    path = tmp_path / f"site.{fmt.upper()}"
    path.write_bytes(data)
    np.testing.assert_allclose(formats.load_point_cloud(path), cloud, atol=6e-4)  # by the extension
    np.testing.assert_allclose(formats.load_point_cloud(data, name="upload"), cloud, atol=6e-4)  # by LASF


def test_las_point_formats_and_versions(cloud):
    for point_format in (0, 1, 6, 8):
        data = laspy_file(cloud, point_format=point_format)
        np.testing.assert_allclose(formats.load_point_cloud(data, fmt="las"), cloud, atol=6e-4)


@pytest.mark.parametrize("fmt", SCAN_FORMATS)
def test_scan_exports_round_trip(cloud, fmt):
    points = formats.load_point_cloud(formats.export_point_cloud(cloud, fmt), fmt=fmt)
    np.testing.assert_allclose(points, cloud, atol=1e-4 if fmt != "e57" else 1e-9)


def test_e57_scans_are_placed_by_their_poses(cloud, tmp_path):
    data = pye57_file(
        tmp_path, [{"data": xyz(cloud[:150])}, {"data": xyz(cloud[150:]), "translation": np.array([10.0, 0, -2])}]
    )
    points = formats.load_point_cloud(data, fmt="e57")
    np.testing.assert_allclose(points[:150], cloud[:150])
    np.testing.assert_allclose(points[150:], cloud[150:] + [10, 0, -2])


def test_e57_invalid_points_dropped(cloud, tmp_path):
    state = np.zeros(len(cloud), dtype=np.int8)
    state[::4] = 1  # the scanner got no return here
    data = pye57_file(tmp_path, [{"data": {**xyz(cloud), "cartesianInvalidState": state}}])
    np.testing.assert_allclose(formats.load_point_cloud(data, fmt="e57"), cloud[state == 0])


@pytest.mark.parametrize("fmt", SCAN_FORMATS)
def test_cut_scans_rejected(cloud, fmt):
    data = formats.export_point_cloud(cloud, fmt)
    for cut in (len(data) // 2, len(data) - 7, 300, 40, 0):
        with pytest.raises(InvalidInput) as info:
            formats.load_point_cloud(data[:cut], fmt=fmt, name=f"site.{fmt}")
        message = str(info.value)
        assert message.startswith(f"site.{fmt}: ") and fmt.upper()[:3] in message, message


def test_cut_las_names_the_missing_bytes(cloud):
    data = laspy_file(cloud)
    with pytest.raises(InvalidInput, match=r"^site.las: truncated LAS: 400 points need \d+ bytes"):
        formats.load_point_cloud(data[: len(data) - 34], fmt="las", name="site.las")


@pytest.mark.parametrize("fmt", SCAN_FORMATS)
def test_garbled_scans_rejected(cloud, fmt):
    data = bytearray(formats.export_point_cloud(cloud, fmt))
    rng = np.random.default_rng(1)
    for _ in range(5):
        bad = bytearray(data)
        at = rng.integers(0, len(bad), 40)
        bad[at[0] : at[0] + 64] = rng.integers(0, 256, len(bad[at[0] : at[0] + 64]), dtype=np.uint8).tobytes()
        try:
            points = formats.load_point_cloud(bytes(bad), fmt=fmt, name=f"site.{fmt}")
        except InvalidInput as exc:
            assert str(exc).startswith(f"site.{fmt}: ")
        else:  # a flip inside coordinates is still a cloud
            assert points.shape[1] == 3 and np.isfinite(points).all()
    with pytest.raises(InvalidInput, match=f"site.{fmt}: not a"):
        formats.load_point_cloud(b"PK\x03\x04 a zip, not a scan" * 20, fmt=fmt, name=f"site.{fmt}")


@pytest.mark.parametrize("fmt", SCAN_FORMATS)
def test_scan_points_limit_from_the_header(cloud, fmt):
    data = formats.export_point_cloud(cloud, fmt)
    with pytest.raises(LimitExceeded) as info:
        formats.load_point_cloud(data, fmt=fmt, name="site", limits=Limits(max_points=399))
    assert (info.value.value, info.value.limit) == (400, 399) and "max_points" in str(info.value)


def test_las_header_count_over_the_limit_reads_nothing(cloud, monkeypatch):
    """A header that declares a billion points is refused before laspy reads a record."""
    data = bytearray(laspy_file(cloud))
    data[247:255] = (10**9).to_bytes(8, "little")  # LAS 1.4's 64-bit point count
    monkeypatch.setattr(laspy.LasReader, "read_points", lambda *a: pytest.fail("read"))
    with pytest.raises(LimitExceeded, match="1000000000 exceeds the limit of 2000000"):
        formats.load_point_cloud(bytes(data), fmt="las")


@pytest.mark.parametrize("compress", [False, True])
def test_las_vlr_count_that_cannot_fit_is_refused_at_once(cloud, compress):
    """laspy would make four billion empty records from these headers (hours) before giving up."""
    clean = laspy_file(cloud, compress=compress)
    name = f"site.{'laz' if compress else 'las'}"
    data = bytearray(clean)
    data[100:104] = (2**32 - 1).to_bytes(4, "little")
    with pytest.raises(
        InvalidInput, match="site.la.: corrupt LA. header: 4294967295 variable-length records cannot fit"
    ):
        formats.load_point_cloud(bytes(data), name=name)
    data = bytearray(clean)
    data[243:247] = (2**32 - 1).to_bytes(4, "little")  # LAS 1.4's extended VLRs
    with pytest.raises(InvalidInput, match="4294967295 extended variable-length records cannot fit"):
        formats.load_point_cloud(bytes(data), name=name)


def test_laz_chunk_table_larger_than_its_points_is_refused(cloud):
    """lazrs would try to allocate this table (tens of GB) and abort the process."""
    data = bytearray(laspy_file(cloud, compress=True))
    point_offset = int.from_bytes(data[96:100], "little")
    table = int.from_bytes(data[point_offset : point_offset + 8], "little")
    data[table + 4 : table + 8] = (2_332_033_025).to_bytes(4, "little")
    with pytest.raises(InvalidInput, match="site.laz: corrupt LAZ chunk table: 2332033025 chunks for 400 points"):
        formats.load_point_cloud(bytes(data), name="site.laz")


def test_laz_chunk_size_lazrs_cannot_allocate_is_refused(cloud):
    data = bytearray(laspy_file(cloud, compress=True))
    chunk_size = data.index((50_000).to_bytes(4, "little"), 375)  # in the LASzip VLR's payload
    data[chunk_size : chunk_size + 4] = (1_996_538_704).to_bytes(4, "little")
    with pytest.raises(InvalidInput, match="site.laz: corrupt LAZ header: chunks of 1996538704 points"):
        formats.load_point_cloud(bytes(data), name="site.laz")


def test_las_nan_cannot_be_written(cloud):
    cloud[3] = np.nan
    with pytest.raises(InvalidInput, match="export_point_cloud: LAS holds integer coordinates"):
        formats.export_point_cloud(cloud, "las")


@pytest.mark.parametrize("fmt, module", [("las", "laspy"), ("laz", "laspy"), ("e57", "pye57")])
def test_missing_extra_named(cloud, monkeypatch, fmt, module):
    data = formats.export_point_cloud(cloud, fmt)
    monkeypatch.setitem(sys.modules, module, None)  # what an import finds when the package is absent
    with pytest.raises(FailedPrecondition, match=rf"reading \S*{fmt.upper()}\S* needs {module}.*cloudsketch\[scans\]"):
        formats.load_point_cloud(data, fmt=fmt)


def test_laz_without_a_backend_names_it(cloud, monkeypatch):
    data = laspy_file(cloud, compress=True)
    monkeypatch.setitem(sys.modules, "lazrs", None)
    monkeypatch.setitem(sys.modules, "laszip", None)
    with pytest.raises(FailedPrecondition, match=r"reading LAZ needs lazrs.*cloudsketch\[scans\]"):
        formats.load_point_cloud(data, fmt="laz")
    np.testing.assert_allclose(formats.load_point_cloud(laspy_file(cloud), fmt="las"), cloud, atol=6e-4)
