"""The compile locks of the numba kernels: a kernel another process is compiling is left for
later, so that two processes starting on a fresh install compile different kernels at once."""

import signal
import subprocess
import sys
import time
import uuid

import pytest
from builders import library_under_ctrl_c, python_sigint_handler

from planecal.solvers.batch_kernel import compile_lock, load_deferred, load_or_defer


def test_a_kernel_whose_lock_is_held_is_loaded_after_the_others():
    busy, free = f"test-busy-{uuid.uuid4().hex}", f"test-free-{uuid.uuid4().hex}"
    calls = []
    with compile_lock(busy):  # as another process compiling it would hold it
        load_or_defer(busy, lambda: calls.append(busy))
        load_or_defer(free, lambda: calls.append(free))
        assert calls == [free]
        with compile_lock(busy, blocking=False) as held:
            assert not held
    load_deferred()
    assert calls == [free, busy]
    load_deferred()  # nothing left
    assert calls == [free, busy]


def test_the_deferred_load_waits_for_the_other_process():
    name = f"test-held-{uuid.uuid4().hex}"
    code = ("import sys, time\nfrom planecal.solvers.batch_kernel import compile_lock\n"
            f"with compile_lock({name!r}):\n    print('held', flush=True)\n    time.sleep(1.0)\n")
    other = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert other.stdout.readline().strip() == "held"
        loaded = []
        load_or_defer(name, lambda: loaded.append(time.monotonic()))
        assert loaded == []
        t0 = time.monotonic()
        load_deferred()
        assert len(loaded) == 1 and loaded[0] - t0 > 0.5  # loaded once the other let go (after its 1 s)
    finally:
        other.wait(timeout=30)


def test_a_slow_load_is_told_once_and_a_quick_one_not_at_all(monkeypatch):
    """A kernel set that loads longer than ``SLOW_LOAD_NOTICE_S`` (it compiles: a fresh install)
    gets one log line saying why nothing else happens; a quick load (from the cache) none."""
    import logging
    import threading

    import planecal.solvers.batch_kernel as bk

    class Collect(logging.Handler):  # on planecal's logger itself: the command line's set-up stops propagation
        def __init__(self):
            super().__init__(logging.INFO)
            self.lines = []

        def emit(self, record):
            self.lines.append(record.getMessage())

    seen = Collect()
    logger = logging.getLogger("planecal")
    monkeypatch.setattr(logger, "level", logging.INFO)
    logger.addHandler(seen)
    try:
        monkeypatch.setattr(bk, "_slow_load_told", threading.Event())
        monkeypatch.setattr(bk, "SLOW_LOAD_NOTICE_S", 0.5)
        load_or_defer(f"test-quick-{uuid.uuid4().hex}", lambda: None)
        time.sleep(0.7)
        assert not [m for m in seen.lines if "compiled kernels" in m]
        monkeypatch.setattr(bk, "SLOW_LOAD_NOTICE_S", 0.05)

        def until_told():  # a load that lasts until the notice is logged (10 s at most: a loaded machine's timer thread)
            deadline = time.monotonic() + 10
            while not [m for m in seen.lines if "compiled kernels" in m] and time.monotonic() < deadline:
                time.sleep(0.01)

        load_or_defer(f"test-slow-{uuid.uuid4().hex}", until_told)
        load_or_defer(f"test-slow-{uuid.uuid4().hex}", lambda: time.sleep(0.3))  # slow too: not told again
    finally:
        logger.removeHandler(seen)
    told = [m for m in seen.lines if "compiled kernels" in m]
    assert len(told) == 1 and "the first run after an install" in told[0], told


@pytest.mark.parametrize("library", ["swallows", "converts", "no_ctrl_c"])
def test_a_ctrl_c_while_a_kernel_loads_is_an_interruption_whatever_the_library_makes_of_it(library):
    """A Ctrl-C while numba loads a cached kernel raises inside llvmlite's ctypes callback, which
    prints and drops it ("swallows"); numba's compiler turns it into a RuntimeError ("converts").
    Either way the load ends with KeyboardInterrupt (the command's exit 130). The switch: the
    same RuntimeError with no Ctrl-C stays an error."""
    with python_sigint_handler():
        with pytest.raises(RuntimeError if library == "no_ctrl_c" else KeyboardInterrupt):
            load_or_defer(f"test-{uuid.uuid4().hex}", library_under_ctrl_c(library))
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the loader put Python's back
