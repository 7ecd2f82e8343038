"""Runs hostile inputs through the command line and the API, each in a forked child with
a time and memory limit, and classifies what happened.

A case is bad input (``expect="error"``: the answer must be one clear line, exit code 2
from the command line or a ``ValueError`` with a one-line message from the API) or valid
input (``expect="ok"``: it must be accepted). Outcomes:

* ``one-line error``: a bad input refused in one line (what every bad input should get);
* ``traceback``: a Python traceback (exit code 1, or an exception other than ValueError);
* ``silent acceptance``: a bad input accepted (exit code 0, 4 or 5; no exception);
* ``hang``: the child ran past its time limit, or past its memory limit (killed);
* ``accepted``: a valid input accepted; ``refused valid``: a valid input refused;
* ``warned``: a setting that has no effect (``expect="warn"``) accepted with a one-line
  warning, as docs/reference.md's contradiction table says (accepted without one: silent).
* ``multi-line error``: refused, but in more than one line or a line over 400 characters.

The child is forked from a parent that has imported drake_aic, so a case costs
milliseconds unless it simulates.
"""

from __future__ import annotations

import dataclasses
import io
import multiprocessing
import os
import resource
import signal
import sys
import tempfile
import time
import traceback
import warnings
from typing import Callable

ONE_LINE = "one-line error"
TRACEBACK = "traceback"
SILENT = "silent acceptance"
HANG = "hang"
ACCEPTED = "accepted"
WARNED = "warned"
REFUSED_VALID = "refused valid"
MULTI_LINE = "multi-line error"
OUTCOMES = (ONE_LINE, MULTI_LINE, TRACEBACK, SILENT, HANG, ACCEPTED, WARNED, REFUSED_VALID)
GOOD = {ONE_LINE, ACCEPTED, WARNED}
MAX_LINE = 400  # characters: longer is not "one short line"


@dataclasses.dataclass
class Case:
    """One input. ``argv``: a command line (``drake-aic`` omitted); or ``call``: a function
    of no arguments (the API). ``expect``: "error" or "ok". ``setup``: called first, in the
    child, with the case's scratch folder (it may create files and return argv/call
    changes as a dict)."""

    name: str
    group: str
    expect: str = "error"
    argv: list | None = None
    call: Callable | None = None
    setup: Callable | None = None
    timeout: float = 60.0  # a valid case gets at least VALID_TIMEOUT (it may simulate on a loaded machine)
    shown: str = ""  # what the table shows as the input (default: argv or the call's text)


@dataclasses.dataclass
class Result:
    case: Case
    outcome: str
    message: str
    seconds: float


def _child(case: Case, scratch: str, conn, memory_bytes: int) -> None:
    """Runs the case; sends (kind, code, message) back: kind "exit" (CLI) or "api"."""
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    os.chdir(scratch)
    err, out = io.StringIO(), io.StringIO()
    sys.stderr, sys.stdout = err, out
    warnings.simplefilter("default")
    try:
        changes = case.setup(scratch) if case.setup is not None else None
        argv = (changes or {}).get("argv", case.argv)
        call = (changes or {}).get("call", case.call)
        if argv is not None:
            from drake_aic.cli import main

            try:
                code = main(list(argv))
            except SystemExit as e:
                code = e.code if isinstance(e.code, int) else (0 if e.code is None else 2)
            conn.send(("exit", code, err.getvalue()))
        else:
            try:
                call()
                conn.send(("api", 0, err.getvalue()))
            except ValueError as e:
                conn.send(("api", 2, str(e)))
            except MemoryError:
                conn.send(("api", "memory", "MemoryError"))
    except MemoryError:
        conn.send(("exit", "memory", "MemoryError"))
    except BaseException:
        conn.send(("exit", 1, err.getvalue() + traceback.format_exc()))
    finally:
        conn.close()


def _classify(case: Case, kind, code, message: str) -> str:
    text = message.strip()
    if code == "memory":
        return HANG
    if "Traceback (most recent call last)" in message or code == 1:
        return TRACEBACK
    lines = [line for line in text.splitlines() if line.strip() and "warning:" not in line]
    if code == 2:
        if case.expect in ("ok", "warn"):
            return REFUSED_VALID
        return ONE_LINE if len(lines) == 1 and len(lines[0]) <= MAX_LINE else MULTI_LINE
    if code in (0, 3, 4, 5, 130, 143, None):
        if case.expect == "warn":
            return WARNED if any("warning:" in line for line in text.splitlines()) else SILENT
        return SILENT if case.expect == "error" else ACCEPTED
    return TRACEBACK


VALID_TIMEOUT = 180.0


def run_case(case: Case, memory_gib: float = 4.0) -> Result:
    """Runs one case in a forked child (time limit ``case.timeout``, address space
    ``memory_gib``) and classifies it."""
    ctx = multiprocessing.get_context("fork")
    parent, child_end = ctx.Pipe(duplex=False)
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="adversarial-") as scratch:
        process = ctx.Process(target=_child, args=(case, scratch, child_end, int(memory_gib * 2**30)))
        process.start()
        child_end.close()
        got = None
        timeout = case.timeout if case.expect == "error" else max(case.timeout, VALID_TIMEOUT)
        if parent.poll(timeout):
            try:
                got = parent.recv()
            except EOFError:
                got = None
        seconds = time.monotonic() - start
        if process.is_alive():
            os.kill(process.pid, signal.SIGKILL)
        process.join(10)
        if got is None:
            if seconds >= timeout:
                return Result(case, HANG, f"no answer within {timeout:g} s", seconds)
            return Result(case, HANG if process.exitcode == -signal.SIGKILL else TRACEBACK,
                          f"the child died (exit code {process.exitcode})", seconds)
    kind, code, message = got
    outcome = _classify(case, kind, code, message)
    return Result(case, outcome, message.strip(), seconds)


def first_line(message: str, limit: int = 160) -> str:
    lines = [line for line in message.splitlines() if line.strip()]
    if not lines:
        return ""
    line = lines[-1] if "Traceback (most recent call last)" in message else lines[0]
    line = line.replace("|", "\\|")
    return line if len(line) <= limit else line[: limit - 1] + "…"
