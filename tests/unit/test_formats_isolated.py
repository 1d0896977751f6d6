"""Decoding in a child process: a decoder that aborts, hangs or eats memory costs that one file, not
the service (services.core.formats.isolated)."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from services.core import formats
from services.core.formats import las
from services.core.formats.isolated import run_isolated
from services.core.limits import InvalidInput, LimitExceeded

from .test_formats_scans import laspy_file


# Module-level: the child gets them by reference. Each is a fault injected on purpose.
def _abort() -> None:
    os.abort()


def _sleep(seconds: float) -> str:
    time.sleep(seconds)
    return "slept"


def _allocate(n_bytes: int) -> int:
    return len(bytearray(n_bytes))


def _raise() -> None:
    raise ValueError("bad magic 0x1234")


def _pid() -> int:
    return os.getpid()


def test_a_result_comes_back_from_another_process():
    assert run_isolated(_pid, name="f", what="test") != os.getpid()
    assert run_isolated(_sleep, 0.0, name="f", what="test") == "slept"


def test_a_decoder_that_aborts_is_that_files_invalid_input():
    with pytest.raises(InvalidInput, match=r"f.laz: the LAZ point data decoder crashed on this file \(exit code -6\)"):
        run_isolated(_abort, name="f.laz", what="LAZ point data")
    assert run_isolated(_sleep, 0.0, name="g", what="test") == "slept"  # and the next file is served


def test_a_decoder_past_its_time_is_killed_and_refused():
    with pytest.raises(InvalidInput, match=r"f.laz: LAZ point data took longer than 0.5 s: refused"):
        run_isolated(_sleep, 600.0, name="f.laz", what="LAZ point data", timeout_s=0.5)


def test_a_decoder_past_its_memory_is_refused():
    with pytest.raises(InvalidInput, match=r"corrupt or truncated LAZ point data \(MemoryError"):
        run_isolated(_allocate, 8 << 30, name="f.laz", what="LAZ point data", memory_bytes=2 << 30)


def test_a_decoder_error_names_it():
    with pytest.raises(InvalidInput, match=r"f.laz: corrupt or truncated LAZ point data \(ValueError: bad magic"):
        run_isolated(_raise, name="f.laz", what="LAZ point data")


def test_one_files_crash_or_timeout_does_not_touch_another_files_decode():
    """Each file has its own child: killing one (timeout) or losing one (abort) leaves the others."""
    results: dict[str, object] = {}

    def decode(key, fn, *args, **kw):
        try:
            results[key] = run_isolated(fn, *args, name=key, what="test", **kw)
        except InvalidInput as exc:
            results[key] = exc

    threads = [
        threading.Thread(target=decode, args=("slow", _sleep, 600.0), kwargs={"timeout_s": 1.0}),
        threading.Thread(target=decode, args=("crash", _abort)),
        threading.Thread(target=decode, args=("good", _sleep, 2.0)),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results["good"] == "slept"
    assert isinstance(results["slow"], InvalidInput) and isinstance(results["crash"], InvalidInput)


def test_laz_that_makes_lazrs_allocate_the_impossible_costs_only_the_request():
    """The chunk table of test_formats_scans, past the header check: lazrs in the child fails its
    allocation (and aborts, or raises) where in the service's process it would end the service."""
    rng = np.random.default_rng(5)
    data = bytearray(laspy_file(rng.normal(size=(400, 3)) * 20 + 500.0, compress=True))
    point_offset = int.from_bytes(data[96:100], "little")
    table = int.from_bytes(data[point_offset : point_offset + 8], "little")
    data[table + 4 : table + 8] = (2_332_033_025).to_bytes(4, "little")
    with pytest.raises(InvalidInput, match="site.laz: .*LAZ point data"):
        run_isolated(las._read_compressed, bytes(data), 400, name="site.laz", what="LAZ point data")
    clean = formats.load_point_cloud(laspy_file(rng.normal(size=(50, 3)), compress=True), name="next.laz")
    assert clean.shape == (50, 3)


def _over_limit() -> None:
    from services.core.limits import check

    check("f.e57 points", 10, 5, "max_points")


def test_a_refusal_raised_in_the_child_keeps_its_kind():
    with pytest.raises(LimitExceeded, match=r"f.e57 points: 10 exceeds the limit of 5 \(max_points\)") as got:
        run_isolated(_over_limit, name="f.e57", what="E57")
    assert (got.value.name, got.value.value, got.value.limit) == ("f.e57 points", 10, 5)


def _complain() -> None:
    os.write(2, b"**** Got an e57 exception: ErrorBadChecksum\n")  # as libE57Format does, past Python
    raise RuntimeError("checksum mismatch")


def test_a_decoders_complaints_on_stderr_stay_out_of_the_services_log(capfd):
    with pytest.raises(InvalidInput, match=r"scan.e57: corrupt or truncated E57 \(RuntimeError: checksum mismatch\)"):
        run_isolated(_complain, name="scan.e57", what="E57")
    assert "e57 exception" not in capfd.readouterr().err


def test_a_corrupt_e57_is_refused_through_the_child():
    data = b"ASTM-E57" + bytes(range(256)) * 8  # the signature, then no E57 at all
    with pytest.raises(InvalidInput, match=r"scan.e57: not a valid E57 file"):
        formats.load_point_cloud(data, name="scan.e57")
