"""The documents cite each other by heading: every cited heading exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [*ROOT.glob("softjax/**/*.py"), *ROOT.glob("experiments/**/*.py"),
           *ROOT.glob("bench/*.py"), *ROOT.glob("tests/*.py"), *ROOT.glob("docs/*.md"),
           *ROOT.glob("*.md")]
# `FILE.md, "Heading"`, `FILE.md "Heading"` or `FILE.md, '## Heading'`
CITATION = re.compile(r"((?:docs/)?[A-Za-z_]+\.md),? ['\"](?:#+ )?([^'\"\n]+)['\"]")


def headings(path: Path) -> set[str]:
    return {line.lstrip("#").strip() for line in path.read_text().splitlines()
            if line.startswith("#")}


def citations():
    for source in SOURCES:
        if source == Path(__file__):
            continue
        for name, heading in CITATION.findall(source.read_text()):
            target = ROOT / name
            if not target.exists() and source.parent.name == "docs":
                target = source.parent / name
            yield source.relative_to(ROOT), target, heading


def test_every_cited_heading_exists():
    missing = []
    for source, target, heading in citations():
        if not target.exists():
            missing.append(f"{source}: {target.name} does not exist")
        elif heading not in headings(target):
            missing.append(f"{source}: {target.relative_to(ROOT)} has no heading {heading!r}")
    assert not missing, "\n".join(missing)


def test_the_citations_are_found():
    # the pattern itself: a document that cites nothing would pass the test above vacuously
    found = {(t.name, h) for _, t, h in citations()}
    assert ("physics.md", "Presets") in found
