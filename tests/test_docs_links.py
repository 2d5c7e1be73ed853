"""The documents' links and the Markdown files that code, tests and documents name all exist.

1. Every relative link and image in README.md and docs/*.md points to a file of the repository,
   and a `#anchor` names a heading of its target (GitHub's slug rules).
2. Every Markdown file name (`*.md`) written in the project's files (Python, Markdown, TOML,
   PX4 parameter files, the Makefile, .ci/run) names a file of the repository: a name with a
   folder is resolved from the root, a bare name from the root or from the citing file's folder.
"""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DOCUMENTS = ["README.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))]
SCANNED = ["*.py", "*.md", "*.toml", "*.params", "Makefile", ".ci/run"]
GENERATED = {"report.md", "summary.md"}
"""Markdown files the programs write (gcs_scripts paper's report, a campaign's summary), not documents of the repository."""

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
MD_NAME = re.compile(r"\b[\w./-]+\.md\b")
FENCE = re.compile(r"^(```|~~~)")


def project_files() -> list[str]:
    """Files git tracks or would add (untracked but not ignored), that exist in the work tree."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", *SCANNED],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return sorted({name for name in out.splitlines() if (ROOT / name).is_file()})


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: markup dropped, lower case, punctuation removed, spaces -> '-'."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)   # a link counts as its text
    text = text.replace("`", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of every heading of a Markdown file (outside code blocks), duplicates numbered."""
    seen: dict[str, int] = {}
    result = set()
    in_code = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line):
            in_code = not in_code
        elif not in_code and (m := re.match(r"#{1,6}\s+(.*?)\s*#*\s*$", line)):
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            result.add(base if n == 0 else f"{base}-{n}")
    return result


def links(path: Path):
    """(line number, target) of each Markdown link and image outside code blocks."""
    in_code = False
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if FENCE.match(line):
            in_code = not in_code
        elif not in_code:
            for m in LINK.finditer(line):
                yield number, m.group(1)


def test_relative_links_and_anchors_resolve():
    problems = []
    for doc in DOCUMENTS:
        source = ROOT / doc
        for number, target in links(source):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):   # http:, https:, mailto: ...
                continue
            file_part, _, anchor = target.partition("#")
            dest = (source.parent / file_part).resolve() if file_part else source
            if not dest.exists():
                problems.append(f"{doc}:{number}: {target}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                problems.append(f"{doc}:{number}: {target}: no heading with anchor #{anchor}")
    assert not problems, "broken links:\n" + "\n".join(problems)


def test_every_named_markdown_file_exists():
    problems = []
    for name in project_files():
        folder = (ROOT / name).parent
        for number, line in enumerate((ROOT / name).read_text(encoding="utf-8").splitlines(), 1):
            for cited in MD_NAME.findall(line):
                if Path(cited).name in GENERATED:
                    continue
                if not ((ROOT / cited).is_file() or (folder / cited).is_file()):
                    problems.append(f"{name}:{number}: {cited}")
    assert not problems, "Markdown files named but not in the repository:\n" + "\n".join(problems)
