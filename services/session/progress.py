"""Where a SubmitSketch sent with a request_id stands, kept in the session's document.

doc["calls"][request_id] = {"state", "stage", "stage_index", "stage_count", "iteration", "started",
"deadline", "detail"}: written at each stage (one small atomic update of the store, so every
replica's GetProgress sees it), and at the end: STORED with the iteration, in the same update
that appends it, or ENDED (cancelled or failed) with why. The newest MAX_CALLS are kept, so a
long session's document stays small. A record still RUNNING past its call's deadline is a call
whose server went away: it counts as ENDED.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from cloudsketch.v1 import session_pb2

RUNNING, STORED, ENDED = "running", "stored", "ended"
SEARCH, RERANK, THUMBNAILS, STORE = "search", "rerank", "thumbnails", "store"
MAX_CALLS = 16
GRACE_S = 10.0  # past a call's deadline, before its RUNNING record counts as ENDED
_STATES = {
    RUNNING: session_pb2.SubmitProgress.RUNNING,
    STORED: session_pb2.SubmitProgress.STORED,
    ENDED: session_pb2.SubmitProgress.ENDED,
}


def plan(reranks: bool) -> tuple[str, ...]:
    """The stages of one SubmitSketch, in order."""
    return (SEARCH, RERANK, THUMBNAILS, STORE) if reranks else (SEARCH, THUMBNAILS, STORE)


@dataclass(frozen=True)
class Call:
    """One SubmitSketch under a request_id: its stages and when it must have ended."""

    request_id: str
    stages: tuple[str, ...]
    started: float
    deadline: float  # unix time; RUNNING after it (and a grace) means its server went away

    def record(self, doc: dict, **fields) -> dict:
        """doc with the call's record updated by fields (a pure edit: the store may run it again)."""
        calls = doc.setdefault("calls", {})
        entry = calls.setdefault(
            self.request_id,
            {
                "state": RUNNING,
                "stage": "",
                "stage_index": 0,
                "stage_count": len(self.stages),
                "iteration": -1,
                "started": self.started,
                "deadline": self.deadline,
                "detail": "",
            },
        )
        if "stage" in fields:
            fields["stage_index"] = self.stages.index(fields["stage"]) + 1
        entry.update(fields)
        for old in sorted(calls, key=lambda r: calls[r]["started"])[:-MAX_CALLS]:
            del calls[old]
        return doc


def state_of(entry: dict, now: float | None = None) -> str:
    now = time.time() if now is None else now
    if entry["state"] == RUNNING and now > entry["deadline"] + GRACE_S:
        return ENDED
    return entry["state"]


def to_proto(request_id: str, entry: dict) -> session_pb2.SubmitProgress:
    state = state_of(entry)
    detail = entry["detail"] or ("the server stopped answering" if state != entry["state"] else "")
    return session_pb2.SubmitProgress(
        request_id=request_id,
        state=_STATES[state],
        stage=entry["stage"],
        stage_index=entry["stage_index"],
        stage_count=entry["stage_count"],
        iteration=entry["iteration"],
        elapsed_s=max(0.0, time.time() - entry["started"]),
        detail=detail,
    )
