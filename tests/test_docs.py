"""The documents hold to the code: every "DESIGN §n" and every ``docs/`` path the code cites exists, every
relative link of the README and of docs/*.md resolves (anchors by GitHub's rules), and the README stays a
front page. Plain text only: no JAX, no package import."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
DESIGN = DOCS / "design.md"

# The Quick start's two commands, literally (issue 23: they never change).
QUICK_START = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install -e . && tsjax run configs/scara.yaml",
    'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[test]" && python -m pytest -q',
)
README_MAX_LINES = 250

SOURCE_DIRS = ("twospace_jax", "benchmarks", "tools", "tests", "configs")
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".txt", ".sh", ".xml"}


def _text_files():
    """Every text file of the code, the tests, the README and docs/ (generated results excluded)."""
    files = [README, *sorted(DOCS.glob("*.md")), ROOT / "pyproject.toml", ROOT / ".ci" / "run"]
    for folder in SOURCE_DIRS:
        for path in sorted((ROOT / folder).rglob("*")):
            if path.is_file() and path.suffix in SUFFIXES and "results" not in path.relative_to(ROOT).parts:
                files.append(path)
    return [f for f in files if f.is_file()]


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _markdown_files():
    return [README, *sorted(DOCS.glob("*.md"))]


def _without_code(text: str) -> str:
    """Markdown text without fenced code blocks and inline code spans (which may span lines)."""
    text = re.sub(r"^(```|~~~).*?^\1[^\n]*$", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`]*`", "", text)


def _without_fences(text: str) -> str:
    return re.sub(r"^(```|~~~).*?^\1[^\n]*$", "", text, flags=re.S | re.M)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: markup dropped, lowercase, punctuation but '-' and '_' dropped,
    spaces to '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link: its text
    text = text.replace("`", "").replace("*", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a markdown file's headings (repeats get -1, -2, ... as on GitHub)."""
    seen: dict[str, int] = {}
    out = set()
    for line in _without_fences(path.read_text()).splitlines():
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        base = slug(m.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def links(path: Path) -> list[str]:
    """The targets of the markdown links and images of a file, outside code."""
    return re.findall(r"\[[^\]]*\]\(\s*([^)\s]+)(?:\s+\"[^\"]*\")?\s*\)", _without_code(path.read_text()))


def design_sections() -> set[int]:
    return {int(n) for n in re.findall(r"^## (\d+)\. ", DESIGN.read_text(), flags=re.M)}


# --------------------------------------------------------------------------------------------
# (a) DESIGN §n


def design_citations() -> list[tuple[str, int]]:
    """(file, n) for every "DESIGN §n" (and every "§m" run on after it: "DESIGN §4, §5")."""
    out = []
    for path in _text_files():
        if path == DESIGN or path == Path(__file__).resolve():
            continue
        for run in re.findall(r"DESIGN\s+((?:§\s?\d+[,;]?\s*(?:and\s+)?)+)", path.read_text(errors="replace")):
            out += [(_rel(path), int(n)) for n in re.findall(r"§\s?(\d+)", run)]
    return out


# The numbered sections of docs/design.md: 1-5 are those the code has cited since it was written.
SECTIONS = ("What it does", "The mathematics", "Simulation", "Contracts: configs, run folder, CLI, API", "Scale",
            "Layers", "Static and traced", "The one-program rule", "The run folder contract", "Extension points")


def test_design_has_its_numbered_sections():
    titles = re.findall(r"^## (\d+)\. (.*)$", DESIGN.read_text(), flags=re.M)
    assert titles == [(str(i), t) for i, t in enumerate(SECTIONS, 1)]
    assert "DESIGN §n in the code means section n of this file" in DESIGN.read_text()


def test_the_code_cites_design_sections():
    cited = {n for _, n in design_citations()}
    assert {2, 3, 4, 5} <= cited, cited  # the code's citations are found at all


def test_every_design_citation_names_a_section():
    sections = design_sections()
    missing = [(f, n) for f, n in design_citations() if n not in sections]
    assert not missing, f"DESIGN §n cited but docs/design.md has no '## n.': {missing}"


# --------------------------------------------------------------------------------------------
# (b) docs/... paths


def test_every_cited_docs_path_exists():
    missing = []
    for path in _text_files():
        text = path.read_text(errors="replace")
        for cited in re.findall(r"(?<![\w/.-])docs/[\w./-]*", text):
            cited = cited.rstrip(".")
            if not (ROOT / cited).exists():
                missing.append((_rel(path), cited))
    assert not missing, missing


# --------------------------------------------------------------------------------------------
# (c) relative links and their anchors


@pytest.mark.parametrize("path", _markdown_files(), ids=_rel)
def test_every_relative_link_resolves(path):
    broken = []
    for target in links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            broken.append(f"{target}: no file {dest}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(f"{target}: no heading #{anchor} in {_rel(dest)}")
    assert not broken, broken


def test_slugs_follow_githubs_rules():
    assert slug("4. Contracts: configs, run folder, CLI, API") == "4-contracts-configs-run-folder-cli-api"
    assert slug("The paper's Table 1") == "the-papers-table-1"
    assert slug("The keys of a `robot:` mapping") == "the-keys-of-a-robot-mapping"
    assert slug("Does learning in two spaces help?") == "does-learning-in-two-spaces-help"
    assert slug("run_dir and sweep-dir") == "run_dir-and-sweep-dir"


# --------------------------------------------------------------------------------------------
# (d) the README is a front page


def test_readme_is_a_front_page():
    text = README.read_text()
    assert len(text.splitlines()) <= README_MAX_LINES
    for command in QUICK_START:
        assert command in text, command
    assert "tsjax run configs/scara.yaml" in text
    assert "docs/two_spaces.png" in text


def test_readme_links_every_doc():
    """Every moved section is one click from the README: every docs/*.md is linked from it."""
    linked = {(ROOT / t.partition("#")[0]).resolve() for t in links(README) if t.startswith("docs/")}
    unlinked = [_rel(p) for p in sorted(DOCS.glob("*.md")) if p.resolve() not in linked]
    assert not unlinked, unlinked


def test_readme_python_example_is_part_of_the_tested_one():
    """The README's short Python example is lines of docs/api.md's example (which tests/test_api.py runs), in
    order."""
    readme = re.search(r"```python\n(.*?)```", README.read_text(), re.S).group(1)
    api = (DOCS / "api.md").read_text().split("\n## Python API\n", 1)[1]
    full = re.search(r"```python\n(.*?)```", api, re.S).group(1).splitlines()
    at = 0
    for line in filter(None, readme.splitlines()):
        assert line in full[at:], line
        at = full.index(line, at) + 1
