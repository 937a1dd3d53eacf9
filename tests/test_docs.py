"""The user's documents: README.md and the generated docs/benchmarks.md stay true to the code and the results."""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from mocap_core.fillers.registry import METHODS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
HISTORY = re.compile(
    r"session \d|this round|last round|round of|previous round|earlier round|rounds ago|\btoday\b|\bwas \d", re.I
)
INSTALL_AND_DEMO = "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && mocap-fill demo"
INSTALL_AND_TEST = 'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && python -m pytest -q'


def _make_docs():
    spec = importlib.util.spec_from_file_location("make_docs", ROOT / "benchmarks" / "make_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _in_git_checkout() -> bool:
    if shutil.which("git") is None:
        return False
    done = subprocess.run(["git", "rev-parse", "--is-inside-work-tree"], cwd=ROOT, capture_output=True, text=True)
    return done.returncode == 0 and done.stdout.strip() == "true"


def test_benchmarks_doc_holds_the_stored_results():
    make_docs = _make_docs()
    text = make_docs.benchmarks_md()
    for dataset in ("cmu41", "gait_pig"):
        results = json.loads((ROOT / "benchmarks" / "results" / f"ablation_{dataset}.json").read_text())
        adaptive = [results["table"][c]["adaptive"]["rmse_mm"] for c in make_docs.COLUMNS]
        row = "| **adaptive** | " + " | ".join(f"{v:.1f}" for v in adaptive) + " |"
        assert row in text, dataset
        assert f"`benchmarks/results/loso_seeds012_{dataset}.json`" in text
    speed = json.loads((ROOT / "benchmarks" / "results" / "fill_speed_adaptive.json").read_text())
    assert f"{speed['rows'][1]['frames_per_s']:,.0f}" in text
    assert not HISTORY.search(text), HISTORY.search(text)


def test_every_table_is_stamped_with_a_commit():
    if not _in_git_checkout():
        pytest.skip("the stamps come from git where a result does not record its commit")
    make_docs = _make_docs()
    for path in sorted((ROOT / "benchmarks" / "results").rglob("*.*")):
        assert make_docs.last_commit(path) != "unknown", path
    text = make_docs.benchmarks_md()
    stamps = set(re.findall(r"\b(?:at|commit) ([0-9a-f]{7,40})\b", text))
    for stamp in stamps:
        found = subprocess.run(["git", "cat-file", "-t", stamp], cwd=ROOT, capture_output=True, text=True)
        assert found.stdout.strip() == "commit", stamp


def test_generated_files_are_up_to_date():
    """docs/benchmarks.md and README's tables are what make_docs.py writes from the stored results."""
    if not _in_git_checkout():
        pytest.skip("the stamps come from git where a result does not record its commit")
    assert _make_docs().main(["--check"]) == 0, "run: python benchmarks/make_docs.py"


def test_readme_is_a_short_users_document():
    text = README.read_text()
    assert len(text.splitlines()) <= 300
    assert INSTALL_AND_DEMO in text and INSTALL_AND_TEST in text
    assert "python -m pytest -q -m slow" in text
    assert not HISTORY.search(text), HISTORY.search(text)
    usage = " ".join(line for line in text.splitlines() if "[--method" in line or "[--methods" in line)
    for method in METHODS:
        assert method in usage, method
    for link in re.findall(r"\]\(((?:docs|benchmarks)/[^)#]+)\)", text):
        if link != "docs/method.md":  # written beside this file by the method's own change
            assert (ROOT / link).exists(), link
