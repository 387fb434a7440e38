"""The repository passes ruff (configuration in ruff.toml)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean():
    ruff = shutil.which('ruff', path=str(Path(sys.executable).parent)) or shutil.which('ruff')
    if not ruff:
        pytest.skip('ruff is not installed (venv-only: make test installs it)')
    out = subprocess.run([ruff, 'check', str(ROOT)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
