"""The README's Python line and the docs' test example run as written from a fresh directory."""

import json
import re
import subprocess
import sys

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.integration


def python_blocks(markdown: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", markdown, flags=re.S)


@pytest.mark.heavy  # the paper's 20 robots (docs/testing.md, "Heavy tests")
def test_readme_python_line_runs_from_a_fresh_directory(tmp_path):
    line = re.search(r"From Python: `([^`]+)`", (ROOT / "README.md").read_text()).group(1)
    done = subprocess.run([sys.executable, "-c", line], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    [summary_path] = list(tmp_path.glob("runs/*/summary.json"))
    summary = json.loads(summary_path.read_text())
    assert [f["kind"] for f in summary["faults"]] == ["kill"]  # replaces the file's (none): one kill
    assert [row["alive"] for row in summary["per_robot"]].count(False) == 1
    assert not summary["per_robot"][3 - 1]["alive"]


@pytest.mark.heavy  # a pytest session of its own, two runs (docs/testing.md, "Heavy tests")
def test_faults_doc_example_passes_from_a_fresh_directory(tmp_path):
    [example] = [b for b in python_blocks((ROOT / "docs" / "faults.md").read_text()) if "def test_" in b]
    (tmp_path / "test_my_swarm.py").write_text(example)
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_my_swarm.py"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:]
    assert "2 passed" in done.stdout
