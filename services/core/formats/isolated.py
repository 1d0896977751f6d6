"""Decoding that could take the whole service down, run in a child process of its own.

A native decoder can abort the process it runs in: lazrs (LAZ) aborts when an allocation fails, and
a crafted file can ask it for tens of gigabytes; libE57Format (E57) is C++ reading untrusted XML and
binary sections, and prints to stderr. The header checks refuse the cases known; for the
rest, each such decode runs in a child forked from a forkserver (which keeps the decoder's modules
imported, so a child starts in milliseconds), with its address space capped. A child that dies,
runs out of memory or overruns its time is that one file's INVALID_ARGUMENT; the service and every
other request go on. One child per file, so a file killed for its time takes nothing else with it.
The child's stderr goes nowhere; what it raises as a ServiceError (a limit, bad input) is raised
as it is.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import resource
import threading
from collections.abc import Callable
from typing import Any

from services.core.errors import ServiceError
from services.core.limits import InvalidInput

from .registry import describe

MEMORY_BYTES = 4 << 30  # a child's address space: far above what max_points of coordinates need
TIMEOUT_S = 120.0  # a decode running longer is refused (a bomb, not a scan)
PRELOAD = ["numpy", "laspy", "lazrs", "pye57"]  # imported once by the forkserver (absent ones are skipped)

_context_lock = threading.Lock()
_context: Any = None


def _forkserver():
    global _context
    with _context_lock:
        if _context is None:
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
            _context = ctx
        return _context


def _child(conn, fn: Callable, args: tuple, memory_bytes: int) -> None:
    try:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
        quiet = os.open(os.devnull, os.O_WRONLY)  # native decoders print their complaints to stderr
        os.dup2(quiet, 2)
        conn.send(("ok", fn(*args)))
    except ServiceError as exc:  # the decoder's own refusal (a limit, bad input), raised as it is
        conn.send(("raise", exc))
    except BaseException as exc:  # a decoder's panic is a BaseException; it still names the problem
        conn.send(("error", describe(exc)))  # text: a library's exception may not unpickle
    finally:
        conn.close()


def run_isolated(
    fn: Callable, *args, name: str, what: str, timeout_s: float = TIMEOUT_S, memory_bytes: int = MEMORY_BYTES
):
    """fn(*args) in a child process (fn and args picklable: a module-level function and plain data):
    its result, or InvalidInput naming the file and `what` was being decoded when the child raised,
    died, or took more than timeout_s."""
    ctx = _forkserver()
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(send, fn, args, memory_bytes), daemon=True)
    child.start()
    send.close()
    try:
        if not receive.poll(timeout_s):
            child.kill()
            raise InvalidInput(name, f"{what} took longer than {timeout_s:g} s: refused")
        try:
            status, value = receive.recv()
        except EOFError:  # the child died before it could answer
            child.join()
            raise InvalidInput(
                name, f"the {what} decoder crashed on this file (exit code {child.exitcode}): corrupt data"
            ) from None
    finally:
        receive.close()
        child.join(timeout=5)
        if child.is_alive():
            child.kill()
            child.join()
    if status == "ok":
        return value
    if status == "raise":
        raise value
    raise InvalidInput(name, f"corrupt or truncated {what} ({value})")
