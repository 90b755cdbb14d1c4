"""The documentation says only what the repository does: README.md and docs/*.md.

* every ``ctr-fmu ...`` command line parses against the real command line (with its ``[...]``
  optional parts left out, put in one at a time, and all put in; ``a|b`` alternatives each tried);
* every ``python -m module`` names an importable module, every ``python path.py`` an existing file,
  and every ``models/*.toml`` a shipped file;
* every relative markdown link resolves to a file, and its ``#anchor`` to a heading there;
* every ``docs/page.md §n.m`` citation in the code names an existing page and section (and item),
  and no docstring cites the design note that is not in the repository.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import re
import shlex
from pathlib import Path

import pytest

from ctr_fmu.cli.main import build_parser

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
CODE = [p for d in ("ctr_fmu", "reference", "tests", "benchmarks") for p in sorted((ROOT / d).rglob("*.py"))]
CODE = [p for p in CODE if p != Path(__file__).resolve()]  # this file's examples are not citations
CODE += sorted((ROOT / "models").glob("*.toml"))

FENCE = re.compile(r"^\s*(```|~~~)\s*(\S*)")
INLINE = re.compile(r"`([^`]+)`")
ENV = re.compile(r"^[A-Z_][A-Z0-9_]*=\S*$")
GROUP = re.compile(r"\[([^\[\]]*)\]")


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


# ------------------------------------------------------------------------------- markdown reading

def _code_lines(text: str):
    """(line number, text) of every code line: fenced (except python), or indented by 4 spaces."""
    fence, lang = None, ""
    for i, line in enumerate(text.splitlines(), 1):
        m = FENCE.match(line)
        if m:
            if fence is None:
                fence, lang = m.group(1), m.group(2)
            elif m.group(1) == fence:
                fence = None
            continue
        if fence is not None:
            if lang not in ("python", "toml", "json", "c"):
                yield i, line.strip()
        elif line.startswith("    ") and line.strip():
            yield i, line.strip()


def _prose_lines(text: str):
    """(line number, text) of every line outside fences."""
    fence = None
    for i, line in enumerate(text.splitlines(), 1):
        m = FENCE.match(line)
        if m:
            fence = m.group(1) if fence is None else (None if m.group(1) == fence else fence)
            continue
        if fence is None:
            yield i, line


def _commands(page: Path):
    """(where, command) for every shell command the page shows: code lines and inline code spans."""
    text = page.read_text(encoding="utf-8")
    seen = []
    for i, line in _code_lines(text):
        seen.append((i, line))
    for i, line in _prose_lines(text):
        if not line.startswith("    "):
            seen.extend((i, span) for span in INLINE.findall(line))
    for i, cmd in seen:
        for part in re.split(r"\s*(?:&&|;)\s*", cmd):
            words = part.split()
            while words and ENV.match(words[0]):
                words = words[1:]
            if words and (words[0] == "ctr-fmu" or words[0] == "python") and len(words) > 1:  # not a name
                yield f"{_rel(page)}:{i}", " ".join(words)


def _alternatives(phrase: str) -> list[str]:
    """``a | b`` phrases, else the product of ``x|y`` words."""
    if " | " in phrase:
        return [p.strip() for p in phrase.split(" | ")]
    words = [w.split("|") if "|" in w else [w] for w in phrase.split()]
    return [" ".join(c) for c in itertools.product(*words)]


def _expansions(cmd: str) -> list[list[str]]:
    """The argument lists a documented command line stands for."""
    groups = [m.group(1) for m in GROUP.finditer(cmd)]
    parts = GROUP.split(cmd)  # text, group, text, group, ..., text
    texts = parts[0::2]

    def assemble(choice):  # choice: one string (possibly empty) per group
        s = texts[0]
        for g, t in zip(choice, texts[1:]):
            s += " " + g + " " + t
        return s

    lines = {assemble([""] * len(groups)), assemble([_alternatives(g)[0] for g in groups])}
    for k, g in enumerate(groups):
        for alt in _alternatives(g):
            lines.add(assemble(["" if j != k else alt for j in range(len(groups))]))
    out = []
    for line in sorted(lines):
        for expanded in _alternatives(line) if "|" in line else [line]:
            out.append(shlex.split(expanded, comments=True))
    return out


COMMANDS = [c for page in PAGES for c in _commands(page)]


def test_the_pages_show_commands():
    clis = [c for _, c in COMMANDS if c.startswith("ctr-fmu")]
    assert len(clis) > 15 and any(c.startswith("python -m ctr_fmu") for _, c in COMMANDS)


def test_readme_is_a_front_page_with_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = text.splitlines()
    assert len(lines) <= 160
    assert any(line.strip() == 'pip install -e ".[dev]" && ctr-fmu scenario' for line in lines)
    assert any(line.strip() == "python -m pytest -q" for line in lines)


def _strict(parser):
    """The parser and its subparsers with abbreviated options refused: the docs spell them out."""
    parser.allow_abbrev = False
    for action in parser._actions:
        for sub in (action.choices or {}).values() if isinstance(action.choices, dict) else ():
            _strict(sub)
    return parser


def _parse(argv):
    try:
        _strict(build_parser()).parse_args(argv)
    except SystemExit as exc:
        return exc.code in (0, None)
    return True


@pytest.mark.parametrize("where, cmd", [c for c in COMMANDS if c[1].startswith("ctr-fmu")],
                         ids=[c[0] for c in COMMANDS if c[1].startswith("ctr-fmu")])
def test_command_line_parses(where, cmd, capsys):
    for argv in _expansions(cmd):
        assert argv[0] == "ctr-fmu", (where, cmd)
        ok = _parse(argv[1:])
        err = capsys.readouterr().err
        assert ok, f"{where}: `{' '.join(argv)}` does not parse:\n{err}"
        for word in argv:
            if word.startswith("models/") and word.endswith(".toml"):
                assert (ROOT / word).is_file(), f"{where}: {word} is not a file of models/"


def test_the_help_names_every_subcommand():
    """``ctr-fmu --help`` opens with the list of subcommands: it lists each of them."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    listed = set(re.search(r"``ctr-fmu (.*?)``", " ".join(parser.description.split())).group(1).split(" | "))
    assert listed == set(sub.choices)


@pytest.mark.parametrize("where, cmd", [c for c in COMMANDS if c[1].startswith("python")],
                         ids=[c[0] for c in COMMANDS if c[1].startswith("python")])
def test_python_command_names_something_that_exists(where, cmd):
    argv = shlex.split(GROUP.sub(" ", cmd), comments=True)
    if argv[1:2] == ["-m"]:
        assert importlib.util.find_spec(argv[2]) is not None, f"{where}: no module {argv[2]}"
        for word in argv[3:]:  # test files named to pytest
            if word.startswith("tests/"):
                assert (ROOT / word.partition("::")[0]).is_file(), f"{where}: no file {word}"
    elif len(argv) > 1 and argv[1].endswith(".py"):
        assert (ROOT / argv[1]).is_file(), f"{where}: no file {argv[1]}"
    else:
        pytest.fail(f"{where}: unrecognised python command `{cmd}`")


# ------------------------------------------------------------------------------------ links

LINK = re.compile(r"\[([^\]]*)\]\(([^)\s]+)\)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def _slug(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    s = title.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def _headings(page: Path):
    """[(level, title)] of a markdown page (outside fences)."""
    out = []
    for _, line in _prose_lines(page.read_text(encoding="utf-8")):
        m = HEADING.match(line)
        if m:
            out.append((len(m.group(1)), m.group(2)))
    return out


def _anchors(page: Path) -> set[str]:
    anchors, counts = set(), {}
    for _, title in _headings(page):
        s = _slug(title)
        n = counts.get(s, 0)
        counts[s] = n + 1
        anchors.add(s if n == 0 else f"{s}-{n}")
    return anchors


def _links(page: Path):
    for i, line in _prose_lines(page.read_text(encoding="utf-8")):
        for _, target in LINK.findall(INLINE.sub("", line)):
            yield i, target


def _broken_links(page: Path) -> list[str]:
    bad = []
    for i, target in _links(page):
        if re.match(r"^[a-z]+:", target):  # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        where = f"{_rel(page)}:{i}: ({target})"
        if not dest.exists():
            bad.append(f"{where}: no file {path}")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(f"{where}: no heading #{anchor} in {_rel(dest)}")
    return bad


@pytest.mark.parametrize("page", PAGES, ids=[_rel(p) for p in PAGES])
def test_relative_links_resolve(page):
    assert _broken_links(page) == []


def test_a_broken_link_is_found(tmp_path):
    (tmp_path / "a.md").write_text("# Title\n\n## 2.1 Some part\n")
    page = tmp_path / "b.md"
    page.write_text("[ok](a.md) [ok](a.md#21-some-part) [no](c.md) [no](a.md#nowhere) `[code](x.md)`\n"
                    "[ok](#local) [web](https://example.org)\n\n## Local\n")
    bad = _broken_links(page)
    assert len(bad) == 2 and "no file c.md" in bad[0] and "no heading #nowhere" in bad[1]


def test_the_readme_links_every_docs_page():
    linked = {(ROOT / t.partition("#")[0]).resolve() for _, t in _links(ROOT / "README.md")}
    assert {p.resolve() for p in PAGES[1:]} <= linked


# ------------------------------------------------------------------------ citations in the code

NUMBER = r"\d+(?:\.\d+)*"
SECTION_REF = re.compile(rf"§({NUMBER})(?:-({NUMBER}))?(?:\s+items?\s+(\d+)(?:-(\d+))?)?")
CITATION = re.compile(rf"docs/([\w-]+\.md)((?:,?\s*§{NUMBER}(?:-{NUMBER})?(?:\s+items?\s+\d+(?:-\d+)?)?)*)")
SECTION_HEADING = re.compile(r"^(\d+(?:\.\d+)*)\.?\s")
ITEM = re.compile(r"^(\d+)\.\s")


def _sections(page: Path) -> dict[str, set[str]]:
    """Numbered section -> the numbers of its list items."""
    out, current = {}, None
    for _, line in _prose_lines(page.read_text(encoding="utf-8")):
        m = HEADING.match(line)
        if m:
            s = SECTION_HEADING.match(m.group(2) + " ")
            current = s.group(1) if s else None
            if current:
                out[current] = set()
            continue
        i = ITEM.match(line)
        if current and i:
            out[current].add(i.group(1))
    return out


def _citations():
    for path in CODE:
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for m in CITATION.finditer(line):
                yield f"{_rel(path)}:{i}", m.group(1), m.group(2)


def _bad_citation(page: str, refs: str) -> str | None:
    target = ROOT / "docs" / page
    if not target.is_file():
        return f"no page docs/{page}"
    sections = _sections(target)
    for m in SECTION_REF.finditer(refs):
        first, last, item, item_last = m.groups()
        for number in filter(None, (first, last)):
            if number not in sections:
                return f"no section {number} in docs/{page}"
        for n in filter(None, (item, item_last)):
            if n not in sections[first]:
                return f"no item {n} in docs/{page} section {first}"
    return None


CITATIONS = list(_citations())


def test_the_code_cites_the_docs():
    assert len(CITATIONS) >= 20


@pytest.mark.parametrize("where, page, refs", CITATIONS, ids=[c[0] for c in CITATIONS])
def test_citation_names_an_existing_section(where, page, refs):
    assert _bad_citation(page, refs) is None, f"{where}: docs/{page}{refs}: {_bad_citation(page, refs)}"


def test_a_wrong_citation_is_found():
    assert _bad_citation("model.md", " §5.2") is None
    assert _bad_citation("model.md", " §4.2 item 7") is None
    assert _bad_citation("model.md", " §9.9") == "no section 9.9 in docs/model.md"
    assert _bad_citation("model.md", " §4.2 item 42") == "no item 42 in docs/model.md section 4.2"
    assert _bad_citation("nowhere.md", " §1") == "no page docs/nowhere.md"


def test_no_citation_of_the_missing_design_note():
    stale = [f"{_rel(p)}:{i}" for p in CODE
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if re.search(r"design note|\bnote \d", line)]
    assert stale == []
