"""Stopping when asked: SIGINT (Ctrl-C) and SIGTERM.

Inside a training loop (:func:`deferring`, the harness's session) the first signal asks the
run to stop: :func:`asked` is what the loop looks at (the harness's ``done()``), so the loop
ends as if its budget were spent, but without the final evaluation — the nodes and the
evaluation process are stopped, the dataset or replay committed and a checkpoint written, and
the run resumes where it stopped. A second SIGINT raises :class:`KeyboardInterrupt` wherever
the main thread is; the run directory stays resumable all the same (every file is written
atomically and the dataset commits after each finished agent run). ``pipeline eval`` defers
too, and stops after the current step (:meth:`pipeline.eval.session.EvalSession.rollout`), so
the stop never lands inside a renderer's constructor. Elsewhere outside a loop (a study's final
evaluation) the first signal raises :class:`KeyboardInterrupt` at once: there is nothing to
save. The command line (:mod:`pipeline.__main__`) installs the
handlers with :func:`handling`, prints one line naming the resume command and exits with
``128 + signal`` (130 for SIGINT, 143 for SIGTERM).

Child processes (agent nodes, the evaluation process) ignore SIGINT: a terminal's Ctrl-C
reaches its whole process group, and the main process stops them in order.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

_STATE: dict = {"signum": None, "deferring": 0}


class Stopped(KeyboardInterrupt):
    """Raised between two pieces of work once a stop was asked (:func:`raise_if_asked`)."""


def asked() -> bool:
    """Whether a stop was asked (a SIGINT or SIGTERM since :func:`handling` began)."""
    return _STATE["signum"] is not None


def signal_name() -> str:
    return signal.Signals(_STATE["signum"]).name if asked() else ""


def raise_if_asked() -> None:
    """Between two pieces of work (a study's runs): :class:`Stopped` once a stop was asked."""
    if asked():
        raise Stopped(signal_name())


def exit_code() -> int:
    """``128 + signal`` of the stop asked: 130 (SIGINT), 143 (SIGTERM)."""
    return 128 + int(_STATE["signum"])


def _handle(signum, _frame) -> None:
    first = _STATE["signum"] is None
    if first:
        _STATE["signum"] = signum
    if first and _STATE["deferring"]:
        again = "; Ctrl-C again to stop at once" if signum == signal.SIGINT else ""
        print(f"{signal.Signals(signum).name}: stopping{again}", file=sys.stderr, flush=True)
    elif first or signum == signal.SIGINT:
        raise KeyboardInterrupt


@contextlib.contextmanager
def handling():
    """SIGINT and SIGTERM ask for a stop while inside (installed even where the shell that
    started the process left SIGINT ignored); the previous handlers come back on the way out."""
    _STATE["signum"] = None
    if threading.current_thread() is not threading.main_thread():  # signals reach it only
        yield
        return
    previous = {s: signal.signal(s, _handle) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def exit_with(code: int) -> None:
    """A command's exit with ``code``; after a stop (130, 143) SIGINT and SIGTERM are ignored
    until the process is gone (the interpreter's own shutdown would otherwise die of a second
    Ctrl-C, not exit 130)."""
    if code in (130, 143):
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
        _forget_uncaught_interrupt()
    sys.exit(code)


def _forget_uncaught_interrupt() -> None:
    """CPython (3.11) marks a :class:`KeyboardInterrupt` that leaves code run by ``exec`` of a
    string (a dataclass's or namedtuple's generated methods, while a module imports) as
    uncaught, even when a caller catches it, and a ``python -m`` process so marked ends by
    killing itself with SIGINT (status -2) instead of its ``sys.exit`` code. The interrupt was
    caught (we are exiting 130 because of it): clear the mark. Best effort: an interpreter
    without the symbol exits as before."""
    import ctypes

    try:
        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (AttributeError, ValueError, OSError):
        pass


@contextlib.contextmanager
def deferring():
    """Inside: the first signal only asks (:func:`asked`); the loop stops at its next look."""
    _STATE["deferring"] += 1
    try:
        yield
    finally:
        _STATE["deferring"] -= 1
