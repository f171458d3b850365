"""The compile locks of the numba kernels: a kernel another process is compiling is left for
later, so that two processes starting on a fresh install compile different kernels at once."""

import subprocess
import sys
import time
import uuid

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
