"""README and docs a newcomer can follow: every relative link resolves (file and heading), the
README stays short and quotes at most two generated blocks, and every `dthrl COMMAND` the pages
(in code), the Makefile and the scripts name is a command the CLI has."""

import glob
import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAGES = [os.path.join(ROOT, "README.md"), *sorted(glob.glob(os.path.join(ROOT, "docs", "*.md")))]
README_MAX_LINES = 150
README_MAX_BLOCKS = 2
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
COMMAND = re.compile(r"(?:^|[\s`(/])dthrl ([a-z][a-z0-9-]*)")


def _read(path: str) -> str:
    with open(path) as f:
        return f.read()


def _prose(text: str) -> str:
    """The page without its fenced code blocks (a link or anchor there is an example)."""
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def heading_slugs(text: str) -> set[str]:
    """The anchors GitHub gives the headings of a Markdown page (a repeated one gets -1, -2, ...)."""
    seen, out = {}, set()
    for line in _prose(text).splitlines():
        if re.match(r"#{1,6} ", line):
            slug = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower()).replace(" ", "-")
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def dead_links(page: str, text: str) -> list[str]:
    """``page: link (why)`` for each relative link of ``text`` (the page at path ``page``) whose
    file or heading does not exist."""
    dead = []
    for target in LINK.findall(_prose(text)):
        if re.match(r"[a-z][a-z+.-]*:", target):  # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        file = os.path.normpath(os.path.join(os.path.dirname(page), path)) if path else page
        if path and not os.path.exists(file):
            dead.append(f"{os.path.relpath(page, ROOT)}: {target} (no file {os.path.relpath(file, ROOT)})")
        elif anchor and file.endswith(".md") and anchor not in heading_slugs(_read(file) if path else text):
            dead.append(f"{os.path.relpath(page, ROOT)}: {target} (no heading #{anchor} there)")
    return dead


def test_every_relative_link_in_readme_and_docs_resolves():
    dead = [d for page in PAGES for d in dead_links(page, _read(page))]
    assert not dead, "dead links:\n" + "\n".join(dead)


def test_the_link_check_sees_a_dead_file_and_a_dead_heading(tmp_path):
    (tmp_path / "other.md").write_text("# Title\n\n## A `code` heading: yes\n\n## Twice\n\n## Twice\n")
    page = str(tmp_path / "page.md")
    good = "[a](other.md) [b](other.md#a-code-heading-yes) [c](other.md#twice-1) [d](#here) [e](https://x.org/y)\n# Here\n"
    assert dead_links(page, good) == []
    bad = "[a](missing.md) [b](other.md#nowhere)\n```\n[c](in-code.md)\n```\n"
    assert [d.rsplit(" (", 1)[1] for d in dead_links(page, bad)] == [
        f"no file {os.path.relpath(str(tmp_path / 'missing.md'), ROOT)})", "no heading #nowhere there)"]


def test_the_readme_is_short_and_quotes_at_most_two_generated_blocks():
    text = _read(os.path.join(ROOT, "README.md"))
    assert text.count("\n") <= README_MAX_LINES, f"README.md has {text.count(chr(10))} lines (at most {README_MAX_LINES})"
    blocks = re.findall(r"<!-- dthrl:results ([\w-]+) -->", text)
    assert len(blocks) <= README_MAX_BLOCKS, f"README.md quotes {blocks}: link the others to docs/RESULTS.md"


def _code(path: str) -> str:
    """What a file gives to run: a page's code blocks and inline code, a Makefile or script whole."""
    text = _read(path)
    if not path.endswith(".md"):
        return text
    return "\n".join(re.findall(r"^```.*?^```", text, flags=re.S | re.M) + re.findall(r"`[^`\n]+`", _prose(text)))


def _named_commands() -> list[tuple[str, str]]:
    files = [*PAGES, os.path.join(ROOT, "Makefile"), *sorted(glob.glob(os.path.join(ROOT, "scripts", "*")))]
    return [(os.path.relpath(path, ROOT), command)
            for path in files if os.path.isfile(path) for command in COMMAND.findall(_code(path))]


def test_every_dthrl_command_the_docs_name_exists():
    """A removed command (an old alias, say) left in a page, the Makefile or a script fails here."""
    from policies.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    unknown = sorted({f"{path}: dthrl {command}" for path, command in _named_commands() if command not in sub.choices})
    assert not unknown, "commands the CLI does not have:\n" + "\n".join(unknown)


@pytest.mark.parametrize("old", ["train-bc", "train-hac", "results", "export-approach"])
def test_the_command_check_sees_an_old_name(old):
    from policies.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert COMMAND.findall(f"run `dthrl {old} --help` first") == [old] and old not in sub.choices
