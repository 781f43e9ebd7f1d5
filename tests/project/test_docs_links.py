"""Every relative link in README.md and docs/ leads somewhere: the file exists, and an anchor into a
Markdown page is one of its `<a id="...">` tags or a heading's GitHub slug. A finding that links an
archive or a seeds table which was never committed is caught here, not by a reader."""

from __future__ import annotations

import functools
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation but hyphens dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@functools.cache  # many links point into the same few pages (SEEDS.md): each is read and parsed once
def _anchors(page: Path) -> set[str]:
    text = page.read_text()
    return set(re.findall(r'<a id="([^"]+)"', text)) | {_slug(h) for h in re.findall(r"^#+ (.*)$", text, re.M)}


def _broken(page: Path) -> list[str]:
    out = []
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):  # a URL, or an anchor on the same page
            continue
        path, _, anchor = target.partition("#")
        linked = page.parent / path
        if not linked.exists():
            out.append(f"{target} (no such file)")
        elif anchor and linked.suffix == ".md" and anchor not in _anchors(linked):
            out.append(f"{target} (no such anchor)")
    return out


def test_the_pages_link_many_files():
    # the pattern finds the links the long pages hold (a broken pattern would find none)
    assert len(LINK.findall((ROOT / "docs" / "dose" / "README.md").read_text())) > 100


def test_every_relative_link_resolves():
    broken = {p.relative_to(ROOT).as_posix(): b for p in PAGES if (b := _broken(p))}
    assert not broken, f"links that lead nowhere: {broken}"
