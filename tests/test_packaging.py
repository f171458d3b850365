"""Every README command works after ``pip install -e .`` alone.

Some packages are needed only by a command the README shows (``snakemake --report`` needs
pygments), not by any import of the library, so no other test would notice them missing. The
test extra pulls several of them in indirectly (pytest depends on pygments), so checking the
import alone cannot fail in a test environment: the test also checks that each one is declared
in ``[project].dependencies``, not only in an extra.
"""

import importlib.util
import re
import tomllib
from pathlib import Path

import pytest

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"

# package name in pyproject -> (import name, the README command that needs it)
COMMAND_ONLY = {
    "pygments": ("pygments", "snakemake --cores 2 --report report.html"),
    "snakemake": ("snakemake", "snakemake --cores 2"),
    "rerun-sdk": ("rerun", "rerun reports/<dataset>/debug.rrd"),
}


def _declared(requirements: list[str]) -> set[str]:
    names = set()
    for req in requirements:
        m = re.match(r"\s*([A-Za-z0-9_.\-]+)", req)
        if m:
            names.add(m.group(1).lower().replace("_", "-"))
    return names


@pytest.mark.parametrize("package", sorted(COMMAND_ONLY))
def test_command_dependency_declared_and_importable(package):
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    module, command = COMMAND_ONLY[package]
    assert package in _declared(project["dependencies"]), (
        f"{package} is needed by the README command `{command}` but is not in [project].dependencies of pyproject.toml"
    )
    assert importlib.util.find_spec(module) is not None, f"{module} (for `{command}`) is not installed"
