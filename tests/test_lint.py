"""ruff (lint and format) over the whole project: CI enforces style through the tests."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("cmd", [["check", "."], ["format", "--check", "."]])
def test_ruff(cmd):
    out = subprocess.run(
        [sys.executable, "-m", "ruff", *cmd], cwd=ROOT, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-1000:]
