"""The whole tree passes the project's lint (ruff.toml: line length 100, pycodestyle, pyflakes)."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_check_passes_on_the_whole_tree():
    ruff = shutil.which('ruff', path=str(Path(sys.executable).parent)) or shutil.which('ruff')
    assert ruff, 'ruff is not installed (requirements-dev.txt)'
    out = subprocess.run([ruff, 'check', '--no-cache', '--output-format', 'concise', str(ROOT)],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, f'ruff check:\n{out.stdout}{out.stderr}'
