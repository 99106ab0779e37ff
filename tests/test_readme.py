"""Every Python example of README.md runs as written (each in a fresh interpreter)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_readme_has_examples():
    assert len(BLOCKS) >= 4


@pytest.mark.fem
@pytest.mark.parametrize("i", range(len(BLOCKS)))
def test_readme_python_example(i, tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    out = subprocess.run(
        [sys.executable, "-c", BLOCKS[i]],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert out.returncode == 0, BLOCKS[i] + "\n" + out.stderr[-3000:]
    assert out.stdout.strip(), "the example printed nothing"


def test_no_figure_is_left_to_be_determined():
    # a figure written before it could be measured carries a "⟨TBD: source⟩" marker until the
    # measurement replaces it
    for doc in ("README.md", "data/README.md", "CHANGELOG.md"):
        text = (ROOT / doc).read_text()
        left = [line.strip()[:80] for line in text.splitlines() if "⟨TBD" in line]
        assert not left, f"{doc}: {left}"
