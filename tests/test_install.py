"""The installed package (``pip install .``, not editable) carries its scenario files."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

SCRIPT = """
import pnsmpc, pathlib
print(pathlib.Path(pnsmpc.__file__).resolve())
for name in pnsmpc.SCENARIO_NAMES:
    net = pnsmpc.load_scenario(name)
    assert net.name == name and net.Tsim == 100, name
"""


def test_installed_package_runs_outside_the_source_tree(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, env=env, capture_output=True, text=True)
    if proc.returncode != 0 and "No module named 'pnsmpc'" in proc.stderr and not os.environ.get("CI"):
        pytest.skip("pnsmpc is not installed in this interpreter (CI installs it with pip install .)")
    assert proc.returncode == 0, proc.stderr
    assert "site-packages" in proc.stdout
