"""Every package of planecal imports on its own, first, in a fresh interpreter: no import
cycle between packages (a module-level check, tests/test_architecture.py, misses one that goes
through a package's ``__init__``)."""

import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "planecal"

PROBE = """
import importlib, sys
failed = []
for name in sys.argv[1:]:
    for m in [m for m in sys.modules if m == "planecal" or m.startswith("planecal.")]:
        del sys.modules[m]
    try:
        importlib.import_module(name)
    except Exception as exc:
        failed.append(f"{name}: {type(exc).__name__}: {exc}")
print("\\n".join(failed))
"""


def test_every_package_imports_first():
    packages = sorted(f"planecal.{p.parent.name}" for p in SRC.glob("*/__init__.py"))
    assert "planecal.trust" in packages and "planecal.estimation" in packages
    r = subprocess.run([sys.executable, "-c", PROBE, *packages], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "", r.stdout


# what reads calibration documents, tabulates and reports (the pipeline's evaluate, report and
# Rerun jobs) does not import the estimation code: its compiled kernels cost each job ~1 s to load
READERS = ["planecal.estimation.outcome", "planecal.io.calibration_document", "planecal.study.evaluate",
           "planecal.study.methods", "planecal.study.rows", "planecal.pipeline.rerun_log", "planecal.trust.report",
           "planecal.unknown_plane.report"]


def test_readers_of_calibration_documents_do_not_load_the_kernels():
    code = ("import importlib, sys\n"
            "seen = lambda: sorted(m for m in sys.modules if m in ('numba', 'planecal.solvers.batch', 'planecal.estimation.ransac'))\n"
            "for m in sys.argv[1:]: importlib.import_module(m)\n"
            "print(seen())\n"
            "import planecal.estimation.procedure\n"  # the switch: the calibration procedure does load them
            "print(seen())")
    r = subprocess.run([sys.executable, "-c", code, *READERS], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    readers, procedure = r.stdout.strip().splitlines()
    assert readers == "[]", readers
    assert "planecal.solvers.batch" in procedure, procedure


def test_the_command_line_starts_without_the_optimiser_and_the_kernels():
    """Building ``planecal``'s parser (``--help``, ``--version``, an option refused before any
    work) imports neither scipy.optimize (0.5 of the 1.05 CPU-s of a start when
    ``planecal.temporal.lag`` imported it at the top) nor the compiled kernels; estimating a lag
    does import the optimiser (and finds the shift of two sine signals)."""
    code = ("import sys\n"
            "from planecal.cli import build_parser\n"
            "build_parser()\n"
            "seen = lambda: sorted(m for m in sys.modules if m in ('scipy.optimize', 'numba'))\n"
            "print(seen())\n"
            "import numpy as np\n"
            "from planecal.temporal import PositionSignal, estimate_lag\n"
            "t = np.arange(200) * 0.05\n"
            "y = 30 * np.sin(2 * np.pi * 0.5 * t)\n"
            "i = np.arange(t.size)\n"
            "est = estimate_lag(PositionSignal(t, y, 'px', i), PositionSignal(t, 20 * np.sin(2 * np.pi * 0.5 * (t - 0.04)), 'mm', i))\n"
            "print(seen())\n"
            "print(est.tracker_lag_s)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    parser, lag, lag_s = r.stdout.strip().splitlines()
    assert parser == "[]", parser
    assert "scipy.optimize" in lag, lag
    assert abs(abs(float(lag_s)) - 0.04) < 1e-3, lag_s  # the 40 ms shift


def test_live_says_a_missing_server_before_loading_the_kernels(tmp_path):
    """``planecal live`` connects before it loads the line detection's compiled kernels, and
    prints an ending without a calibration without loading the estimation's: a refused port is
    said without any kernel, a server that sends nothing without the estimation's (measured from
    a cold numba cache: a refused port 27.5 s -> 0.8 s; Ctrl-C while the line detection compiles
    36 s -> 0.7 s to the exit). The switches: a session loads the line detection when prepared,
    and the estimation's kernels load with the calibration's printer the ending uses when there
    is a calibration."""
    import socket

    with socket.socket() as closed, socket.socket() as silent:
        closed.bind(("127.0.0.1", 0))  # bound, never listening: refused
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)  # the kernel accepts the connection; nothing is ever sent
        code = ("import sys\n"
                "from planecal.cli import main\n"
                "seen = lambda: sorted(m for m in sys.modules if m in ('numba', 'planecal.segmentation.kernels', "
                "'planecal.estimation.scoring'))\n"
                f"rc = main(['live', '--plane', 'unknown', '--port', '{closed.getsockname()[1]}', '--out', {str(tmp_path / 'a')!r}])\n"
                "print(rc, seen())\n"
                f"rc = main(['live', '--plane', 'unknown', '--port', '{silent.getsockname()[1]}', '--timeout', '0.5', "
                f"'--out', {str(tmp_path / 'b')!r}])\n"
                "print(rc, seen())\n"
                "import planecal.cli.calibrate\n"
                "print(seen())")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
        probe = ("import sys\n"
                 "from planecal.live.modes import UnknownPlaneMode\n"
                 "from planecal.live.session import LiveSession\n"
                 "session = LiveSession(UnknownPlaneMode(nominal_spacing_mm=None, speeds={}), background=False)\n"
                 "print('planecal.segmentation.kernels' in sys.modules)\n"
                 "session.prepare()\n"
                 "print('planecal.segmentation.kernels' in sys.modules)")
        p = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    refused, nothing_sent, printer = r.stdout.strip().splitlines()
    assert refused == "2 []", refused
    assert "cannot connect to an OpenIGTLink server" in r.stderr, r.stderr
    assert not (tmp_path / "a").exists()  # nothing written
    assert nothing_sent == "7 ['numba', 'planecal.segmentation.kernels']", nothing_sent  # no_frames, no estimation
    assert "sent nothing" in r.stderr and (tmp_path / "b" / "live.json").is_file(), r.stderr
    assert "planecal.estimation.scoring" in printer, printer
    assert p.returncode == 0 and p.stdout.split() == ["False", "True"], p.stdout + p.stderr[-2000:]


def test_the_command_line_logs_before_it_imports_the_kernels(tmp_path):
    """``planecal calibrate`` sets up its logging before it imports the command's modules (which
    load the compiled kernels), so that the line saying a first run is compiling them reaches the
    terminal: when ``planecal.solvers.batch`` is imported, planecal's logger already has its
    handler."""
    code = ("import importlib.abc, logging, sys\n"
            "seen = []\n"
            "class Hook(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path, target=None):\n"
            "        if name == 'planecal.solvers.batch':\n"
            "            seen.append(len(logging.getLogger('planecal').handlers))\n"
            "        return None\n"
            "sys.meta_path.insert(0, Hook())\n"
            "from planecal.cli import main\n"
            f"rc = main(['calibrate', {str(tmp_path / 'missing')!r}])\n"
            "print(rc, seen)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rc, seen = r.stdout.strip().split(" ", 1)
    assert rc == "2" and seen == "[1]", r.stdout  # a missing dataset is refused, after the kernels' import
