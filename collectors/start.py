"""How agent nodes and evaluation processes start: the fork server, its preloaded modules and
the thread caps its children inherit. Torch-free, so that the command line can start the fork
server first (:func:`prestart`) and let it import torch and torchrl on the second core while
the main process imports them and checks its options, instead of waiting for it when the first
node starts (about 6 s on 2 slow cores)."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading

GL_THREAD_VARIABLES = ("LP_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                       "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS")


@contextlib.contextmanager
def child_environment(threads: int):
    """Set the thread caps in ``os.environ`` while workers are spawned, then restore it.

    Spawned workers inherit the parent's environment at start-up, before they import anything:
    Mesa reads ``LP_NUM_THREADS`` when it loads, which happens while a worker unpickles its env
    factory, too early for :class:`WorkerInit`. ``threads`` caps torch/BLAS; llvmpipe gets
    ``LP_NUM_THREADS=0`` (no rasteriser thread: see :mod:`envs.gl`). Variables the user set are
    kept.
    """
    added = [name for name in GL_THREAD_VARIABLES if name not in os.environ]
    for name in added:  # llvmpipe rasterises in the worker's own thread (see envs.gl)
        os.environ[name] = "0" if name == "LP_NUM_THREADS" else str(int(threads))
    try:
        yield
    finally:
        for name in added:
            os.environ.pop(name, None)


#: What the fork server imports once (:func:`mp_context`): a node or an evaluation process then
#: starts in about 0.1 s instead of importing torch, tensordict and torchrl again (5-10 s on 2
#: busy CPUs). Nothing here renders: each child sets GL up after its fork (see envs.gl), so
#: nothing that imports dm_control's renderer is here. ``pandas``: where it is installed,
#: tensordict imports it on a process's first TensorDictModule output (``TensorDict.from_any``
#: looks for DataFrames), 0.4-0.5 s per child; the server skips a module that is not installed.
PRELOAD = ("torch", "tensordict", "torchrl.collectors", "torchrl.envs", "torchrl.data",
           "torchrl.objectives", "pandas")
#: How node and evaluation processes start: 'forkserver' (default) or 'spawn'.
START_METHOD = os.environ.get("MINDAGGER_START_METHOD", "forkserver")


def mp_context(method: str | None = None):
    """The multiprocessing context of the nodes and the evaluation process.

    'forkserver' (the default; ``MINDAGGER_START_METHOD=spawn`` picks spawn) has spawn's
    semantics (a fresh interpreter's state, the main module re-imported, nothing inherited
    from a parent that has rendered) without its start-up cost: the server imports
    :data:`PRELOAD` once. It is started here under :func:`child_environment`'s thread caps,
    which its children inherit (a forked child does not see later changes of the parent's
    ``os.environ``).
    """
    method = method or START_METHOD
    if method not in ("forkserver", "spawn"):
        raise ValueError(f"MINDAGGER_START_METHOD={method!r}: use 'forkserver' or 'spawn'")
    if method == "forkserver":
        from multiprocessing import forkserver

        multiprocessing.set_forkserver_preload(list(PRELOAD))  # read when the server starts
        unset = multiprocessing.get_start_method(allow_none=True) is None
        with child_environment(1), _sigint_ignored():
            forkserver.ensure_running()
        if unset:  # starting the server fixed the program's start method ('fork'): unfix it,
            multiprocessing.set_start_method(None, force=True)  # as `import torchrl` sets its own
    return multiprocessing.get_context(method)


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while the fork server starts: the server, and every child it forks (the
    nodes, the evaluation process, a study's workers), then ignore it from their first
    instruction. A terminal's Ctrl-C reaches the whole process group; the main process stops
    its children in order, and a child interrupted mid-import would print a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def global_start_method(method: str | None = None):
    """TorchRL's collectors start their workers with the *global* start method, which
    ``import torchrl`` sets to 'spawn': set :func:`mp_context`'s for the ``with`` block (while
    the collector starts its workers), then restore the program's."""
    ctx = mp_context(method)
    previous = multiprocessing.get_start_method(allow_none=True)
    multiprocessing.set_start_method(ctx.get_start_method(), force=True)
    try:
        yield ctx
    finally:
        multiprocessing.set_start_method(previous, force=True)


def prestart() -> None:
    """Start the fork server now, as :func:`mp_context` would when the first worker starts,
    with the off-screen GL backend chosen first (the server's children inherit its
    environment). Does nothing under ``MINDAGGER_START_METHOD=spawn`` or without a backend of
    :data:`envs.gl.BACKENDS` (the server's imports would fail on it, with a traceback): the
    command's own rendering check then reports the problem with its fix."""
    if START_METHOD != "forkserver":
        return
    from envs.gl import BACKENDS, select_backend

    try:
        if select_backend() not in BACKENDS:
            return
    except RuntimeError:
        return
    mp_context()
