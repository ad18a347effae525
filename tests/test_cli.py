import json

import pytest

from tests.procs import swarm_command


def test_reference_writes_summary(tmp_path, paper_path):
    r = swarm_command("reference", paper_path, "--out", tmp_path / "ref")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "ref" / "summary.json").read_text())
    assert summary["robots"] == 20 and summary["ticks"] == 1200


def test_compare_writes_table1(tmp_path, paper_path):
    r = swarm_command("compare", paper_path, "--out", tmp_path / "cmp")
    assert r.returncode == 0, r.stderr
    assert "| 20 |" in (tmp_path / "cmp" / "table1.md").read_text()
    assert (tmp_path / "cmp" / "table1.csv").read_text().startswith("robot,")


@pytest.mark.parametrize("body,needle", [
    ("[swarm]\nrobots = 2\ndt = 0.005\nduration = 1.0\n", "robots = 2"),
    ("[swarm]\nrobots = 5\ndt = 0.005\nduration = 1.0\n[control]\nk_r = -3\n", "k_r = -3"),
    ("not toml at all [", "not valid TOML"),
])
def test_bad_scenario_is_one_line_exit_2(tmp_path, body, needle):
    path = tmp_path / "bad.toml"
    path.write_text(body)
    out = tmp_path / "out"
    r = swarm_command("reference", path, "--out", out)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr
    assert not (out / "summary.json").exists()


def test_existing_run_directory_is_not_overwritten(tmp_path, paper_path):
    out = tmp_path / "ref"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    r = swarm_command("reference", paper_path, "--out", out)
    assert r.returncode == 2 and "not empty" in r.stderr
    assert (out / "keep.txt").read_text() == "precious"
