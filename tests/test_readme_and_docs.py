"""The README is a user's README and the docs hold together (issue 16, section 4).

Pins: README.md is at most 12 000 bytes (the project's limit, as the before-stop hook counts
it); every relative link and image in README.md and docs/*.md names a file of the repository;
neither carries dates or a measurement diary ("the night of", "VM"): they state what is. No DDS,
no models: file reads only.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_BYTES = 12_000

_FENCED = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.M | re.S)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
# [text](target "title") and ![alt](target); the text may hold one level of brackets ("[8]")
_INLINE_LINK = re.compile(
    r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]"  # [text] or ![alt]
    r"\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)"  # (target "title")
)
_REFERENCE_LINK = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s.*)?$", re.M)
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
# what the before-stop hook counts as dated or diary-like (grep -E, case-sensitive)
_DIARY = re.compile(r"20[0-9]{2}-[01][0-9]-[0-3][0-9]|the night of|[^a-z]VM[^a-z]")


def relative_links(markdown: str) -> list[str]:
    """The link and image targets of a Markdown text that name a file (no URL, no bare
    ``#anchor``), without their ``#anchor`` or ``?query``; code blocks and spans are skipped."""
    text = _CODE_SPAN.sub("", _FENCED.sub("", markdown))
    targets = _INLINE_LINK.findall(text) + _REFERENCE_LINK.findall(text)
    files = (re.split(r"[#?]", t, maxsplit=1)[0] for t in targets if not _SCHEME.match(t))
    return [f for f in files if f]


def broken_links(page: Path) -> list[str]:
    """The relative links of ``page`` that resolve to no existing path."""
    links = relative_links(page.read_text(encoding="utf-8"))
    return [link for link in links if not (page.parent / link).exists()]


def diary_lines(text: str) -> list[str]:
    """Lines with a date, "the night of" or "VM" (padded so a line's edges count as non-letters)."""
    return [line for line in text.splitlines() if _DIARY.search(f" {line} ")]


def test_link_extraction_finds_links_and_images_but_not_urls_or_code() -> None:
    text = (
        "See [the bags](docs/bags.md#layout), ![fig](docs/figures/a.png), [MPC of [8]](x.md)\n"
        '[ref]: docs/ref.md "title"\n'
        "[web](https://example.org/a.md), [here](#top), `[code](not.md)`\n"
        "```\n[fenced](not_either.md)\n```\n"
    )
    assert relative_links(text) == ["docs/bags.md", "docs/figures/a.png", "x.md", "docs/ref.md"]


def test_a_missing_link_target_is_reported(tmp_path: Path) -> None:
    (tmp_path / "there.md").write_text("x", encoding="utf-8")
    page = tmp_path / "page.md"
    page.write_text("[a](there.md) [b](missing.md) [c](sub/missing.png)", encoding="utf-8")
    assert broken_links(page) == ["missing.md", "sub/missing.png"]


def test_readme_is_at_most_12000_bytes() -> None:
    size = README.stat().st_size
    assert size <= README_MAX_BYTES, (
        f"README.md is {size} bytes (limit {README_MAX_BYTES}): results, design notes and "
        "details belong in docs/"
    )


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves_to_a_file(page: Path) -> None:
    assert broken_links(page) == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_page_has_no_dates_or_diary_lines(page: Path) -> None:
    assert diary_lines(page.read_text(encoding="utf-8")) == []


def test_diary_lines_are_found() -> None:
    text = "ok line\nmeasured 2026-12-16\non this VM, 2 cores\nthe night of the run\nVMware\n"
    expected = ["measured 2026-12-16", "on this VM, 2 cores", "the night of the run"]
    assert diary_lines(text) == expected
