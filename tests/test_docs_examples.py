"""The README's Python line and the docs' test example run as written from a fresh directory (heavy tests),
and cheaper checks of both in the default suite: what they call exists and takes what they pass."""

import ast
import inspect
import json
import re
import subprocess
import sys

import pytest

from orchestrator import run
from swarmcore.scenario import load_scenario
from tests.conftest import ROOT

pytestmark = pytest.mark.integration


def python_blocks(markdown: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", markdown, flags=re.S)


def readme_line() -> str:
    return re.search(r"From Python: `([^`]+)`", (ROOT / "README.md").read_text()).group(1)


def faults_example() -> str:
    [example] = [b for b in python_blocks((ROOT / "docs" / "faults.md").read_text()) if "def test_" in b]
    return example


def test_readme_python_line_calls_what_exists_with_what_it_takes():
    """The default suite's check of the README's line (the heavy test below runs it): its imports resolve,
    every call binds to its function's signature with the arguments it passes (evaluated for real: the
    faults are built), and ``run``'s scenario loads and takes those faults (robots and times in range)."""
    tree = ast.parse(readme_line())
    namespace: dict = {}
    imports = [node for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))]
    exec(compile(ast.Module(body=imports, type_ignores=[]), "README.md", "exec"), namespace)  # noqa: S102

    def value(node):
        return eval(compile(ast.Expression(body=node), "README.md", "eval"), namespace)  # noqa: S307

    calls = [(value(node.func), node) for node in ast.walk(tree) if isinstance(node, ast.Call)]
    assert run in {func for func, _ in calls}
    for func, call in calls:
        bound = inspect.signature(func).bind(*map(value, call.args), **{k.arg: value(k.value) for k in call.keywords})
        if func is run:
            load_scenario(bound.arguments["scenario"]).with_faults(bound.arguments["faults"])


def test_faults_doc_example_is_collected_from_a_fresh_directory(tmp_path):
    """The default suite's check of docs/faults.md's example (the heavy test below runs it): from a fresh
    directory, pytest finds the ``swarm`` fixture and collects both tests; its imports resolve."""
    (tmp_path / "test_my_swarm.py").write_text(faults_example())
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--collect-only",
                           "--fixtures-per-test", "test_my_swarm.py"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stdout[-3000:]
    assert done.stdout.count("swarm -- ") == 2, done.stdout[-3000:]  # each test's fixture: the plugin's


@pytest.mark.heavy  # the paper's 20 robots (docs/testing.md, "Heavy tests")
def test_readme_python_line_runs_from_a_fresh_directory(tmp_path):
    line = readme_line()
    done = subprocess.run([sys.executable, "-c", line], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    [summary_path] = list(tmp_path.glob("runs/*/summary.json"))
    summary = json.loads(summary_path.read_text())
    assert [f["kind"] for f in summary["faults"]] == ["kill"]  # replaces the file's (none): one kill
    assert [row["alive"] for row in summary["per_robot"]].count(False) == 1
    assert not summary["per_robot"][3 - 1]["alive"]


@pytest.mark.heavy  # a pytest session of its own, two runs (docs/testing.md, "Heavy tests")
def test_faults_doc_example_passes_from_a_fresh_directory(tmp_path):
    (tmp_path / "test_my_swarm.py").write_text(faults_example())
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_my_swarm.py"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:]
    assert "2 passed" in done.stdout
