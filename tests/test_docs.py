"""The docs site and the README: the site builds with ``mkdocs build --strict`` (no broken
link, no missing reference, no page left out of the nav), its API reference renders every
public name of ``vbc_trl.__all__`` from the module that defines it, the README's links reach
files of the repository, and no committed doc names an absolute path of a machine, so that
every command and result in them can be rerun elsewhere."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import vbc_trl

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
REFERENCE = DOCS / "reference"

#: The start of an absolute path of a machine: POSIX scratch, temp and home folders, a
#: Windows drive. Not preceded by a name character, so ``runs/tmp/x`` is a relative path.
MACHINE_PATH = re.compile(r"(?<![\w.~-])(?:/work/|/tmp/|/root/|/home/|/Users/)|(?<![\w])[A-Za-z]:\\")


def machine_paths(text: str) -> list[str]:
    """Each line of ``text`` that names an absolute path of a machine, numbered from 1."""
    return [f"{n}: {line.strip()[:120]}" for n, line in enumerate(text.splitlines(), 1)
            if MACHINE_PATH.search(line)]


def text_files() -> list[Path]:
    """README.md and every file under docs/ that is UTF-8 text (images, MCAP and checkpoints
    are binary and left out)."""
    files = [README]
    for path in sorted(DOCS.rglob("*")):
        if not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data:
            continue
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            continue
        files.append(path)
    return files


@pytest.mark.parametrize("line", [
    "    python recipes/compare_learners.py /work/scratch/runs/hard --out x",
    '"cache_path": "/root/.cache/vbc-trl/oracle.json"',
    "bench output in /tmp/bench.json",
    "`/home/user/runs`",
    "(/Users/me/vbc-trl)",
    r'"checkpoint": "C:\\runs\\epoch_000488.ckpt"',
])
def test_the_check_finds_a_machine_path(line):
    assert len(machine_paths(line)) == 1, line


@pytest.mark.parametrize("line", [
    "    python recipes/compare_learners.py RUNS/hard --out docs/learners/hard",
    '"cache_path": "~/.cache/vbc-trl/oracle.json"',
    "runs/tmp/seed0 and results/work/x",
    "a ratio 1:2 and an escape \\n",
])
def test_the_check_passes_a_relative_path(line):
    assert machine_paths(line) == [], line


def test_no_doc_names_an_absolute_path_of_a_machine():
    files = text_files()
    assert README in files
    assert DOCS / "results.md" in files
    found = {str(p.relative_to(ROOT)): machine_paths(p.read_text(encoding="utf-8")) for p in files}
    assert {name: lines for name, lines in found.items() if lines} == {}


def test_the_site_builds_strict(tmp_path):
    """``mkdocs build --strict`` from the repository root: any broken link, missing anchor,
    unresolved reference, page outside the nav or docstring the handler cannot read fails."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT)}
    site = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    page = (site / "reference" / "deploy" / "index.html").read_text(encoding="utf-8")
    assert 'id="vbc_trl.deploy.controller.ServoController"' in page
    assert 'id="vbc_trl.deploy.controller.ServoController.step"' in page


def test_the_reference_renders_every_public_name_from_its_module():
    blocks = set()
    for page in REFERENCE.glob("*.md"):
        blocks |= set(re.findall(r"^::: (vbc_trl\.[\w.]+)$", page.read_text(encoding="utf-8"), re.M))
    expected = {f"vbc_trl.{vbc_trl._EXPORTS[name]}.{name}" for name in vbc_trl.__all__}
    assert blocks == expected


def _readme_links() -> list[str]:
    return re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README.read_text(encoding="utf-8"))


def test_the_readme_links_reach_files_of_the_repository():
    local = [link for link in _readme_links() if "://" not in link]
    assert len(local) >= 10
    assert [link for link in local if not (ROOT / link).is_file()] == []


def test_the_readme_reaches_the_results_and_the_controller_reference_in_one_click():
    links = set(_readme_links())
    assert "docs/results.md" in links
    assert "docs/reference/deploy.md" in links
    assert "python recipes/dspg.py" in README.read_text(encoding="utf-8")
