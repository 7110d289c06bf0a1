"""Every figure the README and docs quote from a results file matches that file, and every relative
link in them resolves.

A figure quoted in prose carries a marker naming its source, `<!-- fig FILE KEY FMT -->0.114`
(scripts/readme_tables.py). In the README, a paragraph that cites a results file must mark every
decimal figure it quotes, so a figure cannot be quoted from a file without being checked."""

from __future__ import annotations

import importlib.util
import re

import pytest

from tests.conftest import REPO

spec = importlib.util.spec_from_file_location("readme_tables", REPO / "scripts" / "readme_tables.py")
readme_tables = importlib.util.module_from_spec(spec)
spec.loader.exec_module(readme_tables)

DOCS = readme_tables.doc_files()
IDS = [p.relative_to(REPO).as_posix() for p in DOCS]
DECIMAL = re.compile(r"(?<![\w.])\d+\.\d+(?![\w.])")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


@pytest.mark.parametrize("path", DOCS, ids=IDS)
def test_every_quoted_figure_matches_its_results_file(path):
    wrong = [
        (m.group(0), written, want) for m, written, want in readme_tables.figures(path.read_text()) if written != want
    ]
    assert not wrong, wrong


def test_the_readme_quotes_its_figures_through_markers():
    text = (REPO / "README.md").read_text()
    assert len(readme_tables.figures(text)) >= 3


def test_a_wrong_figure_in_prose_is_caught(tmp_path, capsys):
    text = (REPO / "README.md").read_text()
    m, written, _ = readme_tables.figures(text)[0]
    edited = text[: m.end()] + "9" + text[m.end() :]
    (tmp_path / "README.md").write_text(edited)
    assert readme_tables.main(["--readme", str(tmp_path / "README.md")]) == 1
    assert "+" + text.splitlines()[text[: m.end()].count("\n")] in capsys.readouterr().out


def _prose_paragraphs(text: str):
    """Paragraphs outside generated blocks and code fences."""
    text = readme_tables.MARKER.sub("", text)
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return [p for p in text.split("\n\n") if p.strip()]


def test_readme_paragraphs_citing_results_mark_every_figure():
    unmarked = []
    for para in _prose_paragraphs((REPO / "README.md").read_text()):
        if "docs/results/" not in para:
            continue
        bare = readme_tables.FIGURE.sub("", para)
        for m, written, _ in readme_tables.figures(para):
            bare = bare.replace(readme_tables.FIGURE.sub("", m.group(0)) + written, "", 1)
        marked = {w for _, w, _ in readme_tables.figures(para)}
        for number in DECIMAL.findall(bare):
            if not any(number in w for w in marked):
                unmarked.append((number, para[:60]))
    assert not unmarked, unmarked


def _anchors(path) -> set[str]:
    """GitHub's heading anchors of a markdown file."""
    found = set()
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            found.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return found


@pytest.mark.parametrize("path", DOCS, ids=IDS)
def test_every_relative_link_resolves(path):
    broken = []
    for target in LINK.findall(re.sub(r"```.*?```", "", path.read_text(), flags=re.S)):
        if re.match(r"[a-z]+:", target):
            continue  # https:, mailto:
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            broken.append(target)
    assert not broken, broken


def test_the_docs_index_lists_every_page():
    index = (REPO / "docs" / "README.md").read_text()
    pages = sorted(p.name for p in (REPO / "docs").glob("*.md") if p.name != "README.md")
    missing = [name for name in pages if f"]({name})" not in index]
    assert not missing, missing


@pytest.mark.parametrize("path", DOCS, ids=IDS)
def test_no_tracker_references(path):
    """There is no issue tracker for a reader: no "issue N" anywhere in the docs."""
    assert not re.search(r"\bissues? #?\d+", path.read_text(), re.I)


def test_every_results_file_is_shown_in_a_doc():
    orphans = [
        p.relative_to(REPO).as_posix()
        for p in sorted((REPO / "docs" / "results").rglob("*.json"))
        if readme_tables._shown_in(p, REPO) == "-"
    ]
    assert not orphans, orphans
