"""The progress record a SubmitSketch with a request_id keeps in its session's document."""

from __future__ import annotations

from cloudsketch.v1 import session_pb2
from services.session import progress


def test_a_call_records_its_stages_in_order_and_ends_stored():
    call = progress.Call("r1", progress.plan(True), started=100.0, deadline=130.0)
    doc = call.record({}, stage=progress.RERANK)
    entry = doc["calls"]["r1"]
    assert (entry["state"], entry["stage"], entry["stage_index"], entry["stage_count"]) == ("running", "rerank", 2, 4)
    call.record(doc, state=progress.STORED, iteration=3)
    reply = progress.to_proto("r1", doc["calls"]["r1"])
    assert reply.state == session_pb2.SubmitProgress.STORED and reply.iteration == 3 and reply.stage == "rerank"


def test_a_running_record_past_its_deadline_counts_as_ended():
    call = progress.Call("r", progress.plan(False), started=0.0, deadline=30.0)
    entry = call.record({}, stage="search")["calls"]["r"]
    assert progress.state_of(entry, now=30.0 + progress.GRACE_S - 1) == progress.RUNNING
    assert progress.state_of(entry, now=30.0 + progress.GRACE_S + 1) == progress.ENDED
    assert "stopped answering" in progress.to_proto("r", entry).detail  # its clock is long past 30 s


def test_only_the_newest_calls_are_kept():
    doc = {}
    for i in range(progress.MAX_CALLS + 5):
        progress.Call(f"r{i}", progress.plan(False), started=float(i), deadline=1e12).record(doc, stage="store")
    assert sorted(doc["calls"], key=lambda r: int(r[1:])) == [f"r{i}" for i in range(5, progress.MAX_CALLS + 5)]
