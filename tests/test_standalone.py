"""The repository stands alone: a fresh clone has everything its files refer to.

* No tracked text file names a path outside the repository (a machine's work folders, a notes folder
  beside the checkout) or the notes and briefs that only the original developers had.
* No Python file climbs above the repository with ``Path(__file__).parents[k]``.
* Every relative link of the user documentation (README.md, CONTRIBUTING.md, docs/*.md) resolves to a
  tracked file or folder of the repository, and a ``#fragment`` to a heading of the linked page.

The forbidden names are assembled from parts below, so this file does not match its own patterns.
"""

from __future__ import annotations

import re
import subprocess
from functools import cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

_SLASH = "/"
#: (label, compiled pattern) of what no tracked file may contain
FORBIDDEN = [
    ("a notes folder beside the checkout", re.compile(re.escape(".." + _SLASH + "shared"))),
    ("a machine path", re.compile(re.escape(_SLASH + "work" + _SLASH))),
    ("a machine path", re.compile(re.escape(_SLASH + "root" + _SLASH))),
    ("a machine path", re.compile(re.escape(_SLASH + "tmp" + _SLASH + "rbt"))),
    ("the original model notes (cite docs/model.md E1-E9)", re.compile("model" + "-notes", re.IGNORECASE)),
    ("the parallel-work brief", re.compile("HELPERS" + "_BRIEF", re.IGNORECASE)),
]
#: user documentation whose relative links must resolve
DOCS = ["README.md", "CONTRIBUTING.md", "docs/*.md"]
_UNTRACKED_TREES = {".git", ".venv", "build", "install", "log", "out", "__pycache__"}


@cache
def tracked_files() -> tuple[str, ...]:
    """``git ls-files`` (repository-relative POSIX paths); outside a git checkout, every file of the tree."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, check=True, capture_output=True).stdout
        return tuple(sorted(p for p in out.decode("utf-8").split("\0") if p))
    except (OSError, subprocess.CalledProcessError):
        files = (p for p in REPO.rglob("*") if p.is_file())
        rel = (p.relative_to(REPO) for p in files)
        return tuple(sorted(r.as_posix() for r in rel if not (_UNTRACKED_TREES & set(r.parts))))


def _text(rel: str) -> str | None:
    """The file's text; None for a binary file (NUL byte or not UTF-8) or one deleted in the work tree."""
    path = REPO / rel
    if not path.is_file():
        return None
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def forbidden_references(rel: str, text: str) -> list[str]:
    hits = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        for label, pattern in FORBIDDEN:
            m = pattern.search(line)
            if m:
                hits.append(f"{rel}:{lineno}: {m.group(0)!r} ({label}): {line.strip()[:100]}")
    return hits


def test_tracked_files_are_found() -> None:
    # guards the listing: the repository has these files, so not finding them means the listing is broken
    assert {"README.md", "CONTRIBUTING.md", "docs/interfaces.md", "docs/model.md"} <= set(tracked_files())


def test_patterns_catch_what_they_must() -> None:
    # each pattern on a line it must match (assembled from parts, like the patterns themselves)
    samples = [".." + "/shared/docs/x.md", "/work" + "/main/src", "/root" + "/.cache", "/tmp" + "/rbt/brief.md",
               "see Model" + "-Notes item 4", "docs/HELPERS" + "_BRIEF.md"]
    for sample, (label, pattern) in zip(samples, FORBIDDEN, strict=True):
        assert pattern.search(sample), (label, sample)
    assert forbidden_references("x", "a docs/model.md E4 citation, a tmp_path, /tmp/pytest-of-x") == []


def test_no_tracked_file_refers_outside_the_repository() -> None:
    hits = []
    for rel in tracked_files():
        text = _text(rel)
        if text is not None:
            hits += forbidden_references(rel, text)
    assert not hits, "files that refer to what a fresh clone does not have:\n" + "\n".join(hits)


_PARENTS = re.compile(r"Path\(__file__\)(?:\.resolve\(\))?(?:\.parents\[(\d+)\]|((?:\.parent\b)+))")


def test_no_python_file_climbs_above_the_repository() -> None:
    # Path(__file__).parents[k] of a file at depth d (d path parts) is the repository root for k = d - 1
    bad = []
    for rel in tracked_files():
        if not rel.endswith(".py"):
            continue
        text = _text(rel) or ""
        depth = len(Path(rel).parts)
        for m in _PARENTS.finditer(text):
            k = int(m.group(1)) if m.group(1) is not None else m.group(2).count(".parent") - 1
            if k >= depth:
                bad.append(f"{rel}: {m.group(0)} leaves the repository (root is parents[{depth - 1}])")
    assert not bad, "\n".join(bad)


# ----------------------------------------------------------------------------- documentation links
_FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
_INLINE_CODE = re.compile(r"`[^`\n]*`")
_LINK = re.compile(r"!?\[[^\]\n]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_REF_DEF = re.compile(r"^\s{0,3}\[[^\]\n]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.MULTILINE)
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def doc_files() -> list[str]:
    files = tracked_files()
    return sorted({f for f in files for g in DOCS if Path(f).match(g) and f.count("/") == g.count("/")})


def links(markdown: str) -> list[str]:
    """Link targets outside code blocks and inline code (inline and reference-style, images included)."""
    prose = _INLINE_CODE.sub("", _FENCE.sub("", markdown))
    return [*_LINK.findall(prose), *_REF_DEF.findall(prose)]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, markup and punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*]|<[^>]+>", "", heading.strip().lower())  # underscores stay (GitHub keeps them)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(markdown: str) -> set[str]:
    prose = _FENCE.sub("", markdown)
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", prose, re.MULTILINE)}


def test_link_parsing() -> None:
    md = ("See [a](docs/a.md#x-y), ![p](img.png \"t\"), [web](https://example.org), `[no](code.md)`,\n"
          "```\n[no](fenced.md)\n```\n[r]: ../other.md\n")
    assert links(md) == ["docs/a.md#x-y", "img.png", "https://example.org", "../other.md"]
    assert slug("The two normalisations of friction") == "the-two-normalisations-of-friction"
    assert slug("Node `estimator` (`scripts/ros2run.sh`)") == "node-estimator-scriptsros2runsh"
    assert anchors("# A b\n```\n# not\n```\n## C, d\n") == {"a-b", "c-d"}


def test_documentation_is_found() -> None:
    assert {"README.md", "CONTRIBUTING.md", "docs/interfaces.md", "docs/model.md",
            "docs/architecture.md"} <= set(doc_files())


@pytest.mark.parametrize("doc", doc_files())
def test_relative_links_resolve_inside_the_repository(doc: str) -> None:
    files = set(tracked_files())
    folders = {str(p) for f in files for p in Path(f).parents}
    page = REPO / doc
    bad = []
    for target in links(page.read_text(encoding="utf-8")):
        if _SCHEME.match(target):
            continue  # a web address, not a file of the repository
        path_part, _, fragment = target.partition("#")
        dest = (page.parent / path_part).resolve() if path_part else page
        try:
            rel = dest.relative_to(REPO).as_posix()
        except ValueError:
            bad.append(f"{target}: outside the repository")
            continue
        if rel not in files and rel not in folders:
            bad.append(f"{target}: no tracked file or folder {rel}")
            continue
        if fragment and rel.endswith(".md") and fragment not in anchors((REPO / rel).read_text(encoding="utf-8")):
            bad.append(f"{target}: {rel} has no heading with the anchor #{fragment}")
    assert not bad, f"{doc}:\n" + "\n".join(bad)
