"""Every script in examples/ runs in its quick mode (a subprocess, as a user would run it)."""

import glob
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = sorted(glob.glob(os.path.join(ROOT, "examples", "*.py")))


def test_there_are_examples():
    assert EXAMPLES, "examples/ holds no scripts"


@pytest.mark.parametrize("script", EXAMPLES, ids=os.path.basename)
def test_example_runs_quick(script, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    # cwd is a temporary folder: scripts write their outputs relative to it
    proc = subprocess.run([sys.executable, script, "--quick"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{os.path.basename(script)} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-4000:]}"
