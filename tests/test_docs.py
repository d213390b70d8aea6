"""docs/model.md: its parameter tables match the code, every reference to it names a section
that exists, and no file of the repository refers to a document outside it."""

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "model.md"
_SKIP_DIRS = {".git", "build", "dist", "results", "__pycache__", ".pytest_cache", ".ruff_cache"}


def _tables():
    spec = importlib.util.spec_from_file_location("parameter_tables",
                                                  ROOT / "docs" / "parameter_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.tables()


def _repo_text_files():
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                             cwd=ROOT, capture_output=True, text=True, timeout=30, check=True)
        paths = [ROOT / p for p in out.stdout.splitlines()]
    except (OSError, subprocess.SubprocessError):
        paths = []
        for d, dirs, files in os.walk(ROOT):
            dirs[:] = [x for x in dirs if x not in _SKIP_DIRS and not x.endswith(".egg-info")]
            paths += [Path(d) / f for f in files]
    for p in paths:
        if p.is_file() and p.suffix not in (".png", ".fmu", ".ssp", ".so", ".pyc", ".whl"):
            try:
                yield p, p.read_text(encoding="utf-8")
            except UnicodeDecodeError:
                continue


def _sections() -> set[int]:
    return {int(m) for m in re.findall(r"^## (\d+)\. ", MODEL.read_text(), re.M)}


@pytest.mark.parametrize("marker", ["crane-parameters", "crane-solver", "wind-parameters"])
def test_parameter_tables_match_the_code(marker):
    text = MODEL.read_text()
    m = re.search(rf"<!-- begin {marker} -->\n(.*?)\n<!-- end {marker} -->", text, re.S)
    assert m, f"docs/model.md has no {marker} block"
    assert m.group(1) == _tables()[marker], "run python docs/parameter_tables.py --write"


def test_every_parameter_has_a_known_provenance():
    """A provenance line that is not paper / calibrated / standard / assumed fails the
    generator, so a new parameter without a reason cannot slip into the table."""
    rows = [line for t in _tables().values() for line in t.splitlines()[2:]]
    assert len(rows) > 30


def test_sections_are_numbered_in_order():
    text = MODEL.read_text()
    numbers = [int(m) for m in re.findall(r"^## (\d+)\. ", text, re.M)]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) >= 14


def test_references_to_the_model_name_existing_sections():
    sections = _sections()
    ref = re.compile(r"docs/model\.md,?\s+(?:sections?\s+)?(\d+)(?:\s*-\s*(\d+))?")
    bad = []
    for path, text in _repo_text_files():
        for m in ref.finditer(text):
            lo = int(m.group(1))
            hi = int(m.group(2) or lo)
            if not (lo <= hi and set(range(lo, hi + 1)) <= sections):
                bad.append(f"{path.relative_to(ROOT)}: {m.group(0)!r}")
        # "section N of docs/model.md"-style and bare "section N" inside docs/model.md itself
        if path == MODEL:
            for m in re.finditer(r"sections? (\d+)(?:-(\d+))?", text):
                lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
                if not set(range(lo, hi + 1)) <= sections:
                    bad.append(f"docs/model.md: {m.group(0)!r}")
    assert not bad, bad


def test_no_file_refers_to_a_document_outside_the_repository():
    outside = ["MODEL" + ".md", "/work/" + "shared", "shared project " + "folder",
               "seed/" + "000_", "next " + "issue", "later " + "issue"]
    bad = [f"{path.relative_to(ROOT)}: {word!r}" for path, text in _repo_text_files()
           for word in outside if word in text]
    assert not bad, bad


def test_the_readme_points_at_the_model():
    assert "docs/model.md" in (ROOT / "README.md").read_text()


# -- the front page and the docs site ---------------------------------------------------------

README = ROOT / "README.md"
DOCS = ROOT / "docs"
_SETUP = re.compile(r"^ {4}(pip install .*?)\s+# (the main job|the tests)$", re.M)


def _setup_commands(text: str) -> dict[str, str]:
    return {why: cmd.strip() for cmd, why in _SETUP.findall(text)}


def test_the_readme_is_a_front_page():
    lines = README.read_text().splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines: move the manual to docs/"


def test_the_readme_set_up_commands_are_those_of_getting_started_and_ci():
    readme = _setup_commands(README.read_text())
    assert readme == {"the main job": "pip install -e . && crane-cosim run",
                      "the tests": "pip install -e '.[test]' && python -m pytest -q"}, readme
    assert _setup_commands((DOCS / "getting-started.md").read_text()) == readme
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install -e '.[test]'" in ci and re.search(r"^python -m pytest -q$", ci, re.M)
    assert re.search(r"^mkdocs build --strict", ci, re.M), "CI builds the docs site"


def test_the_readme_links_resolve_and_its_parts_exist():
    text = README.read_text()
    links = [m for m in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
             if not m.startswith(("http://", "https://"))]
    assert len(links) >= 15
    missing = [m for m in links if not (ROOT / m).exists()]
    assert not missing, missing
    parts = re.findall(r"^\| `([^`]+)` \|", text, re.M)
    for p in ("crane_cosim/engine/", "crane_cosim/app/", "crane_cosim/cli/",
              "crane_cosim/faults/", "crane_cosim/ensemble/", "crane_cosim/hil/",
              "crane_cosim/calibrate/", "crane_cosim/dashboard/", "crane_cosim/build/", "ssp/",
              "crane_fmu/",
              "wind_fmu/", "crane_drives/", "crane_cosim_fmi/", "bench/", "tests/", "docs/",
              "examples/"):
        assert p in parts, p
    assert not [p for p in parts if not (ROOT / p).exists()]
    assert (ROOT / "ssp" / "calibrated").is_dir() and "ssp/calibrated/" in text


def test_every_docs_page_is_in_the_nav_and_every_nav_entry_exists():
    yml = (ROOT / "mkdocs.yml").read_text()
    nav = set(re.findall(r"^\s+- (?:[^:\n]+: )?([\w/.-]+\.md)$", yml, re.M))
    pages = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md")}
    assert pages == nav, (pages - nav, nav - pages)


def test_the_examples_are_linked_from_the_docs():
    page = (DOCS / "examples.md").read_text()
    for script in sorted((ROOT / "examples").glob("*.py")):
        assert f'--8<-- "examples/{script.name}"' in page, script.name


def test_the_docs_site_builds_strictly(tmp_path):
    """``mkdocs build --strict``: a broken link, anchor, snippet or API reference fails."""
    pytest.importorskip("mkdocs")
    pytest.importorskip("material")
    pytest.importorskip("mkdocstrings")
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir",
                        str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                       timeout=300, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "WARNING" not in r.stderr, r.stderr
    assert (tmp_path / "site" / "api" / "engine" / "index.html").is_file()


def test_the_readme_script_is_the_documented_one():
    """The README's short script is the one docs/master.md documents (same lines)."""
    block = re.search(r"## A short script\n\n```python\n(.*?)```", README.read_text(),
                      re.S).group(1)
    assert "from crane_cosim import run" in block
    assert f"```python\n{block}```" in (DOCS / "master.md").read_text()
