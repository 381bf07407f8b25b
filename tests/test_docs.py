"""The docs' links hold: every relative link and image in README.md, CHANGELOG.md, docs/**/*.md
and the packages' READMEs reaches a file of the repository, and every ``#fragment`` a heading of
the page it points to, by GitHub's rule for heading anchors.

The Markdown is parsed by markdown-it-py (CommonMark with tables, as GitHub renders them), so a
link in a table, an image or a reference-style link counts, and a URL in a code block does not.
"""

from pathlib import Path
import re
import sys
from urllib.parse import unquote, urlsplit

from markdown_it import MarkdownIt
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('tvc_core', 'tvc_ros', 'tvc_plant_node', 'tvc_controller_node', 'tvc_autopilot_node',
            'tvc_bringup', 'tvc_canopen_driver', 'tvc_campaign')
PARSER = MarkdownIt('commonmark').enable('table')


def pages() -> list[Path]:
    found = [ROOT / 'README.md', ROOT / 'CHANGELOG.md', *sorted((ROOT / 'docs').rglob('*.md'))]
    found += [ROOT / p / 'README.md' for p in PACKAGES if (ROOT / p / 'README.md').exists()]
    return [p for p in found if p.exists()]


def github_slug(text: str) -> str:
    """A heading's anchor as GitHub makes it (github-slugger, which no Python package ports):
    lower case, every character but letters, digits, '_', '-' and ' ' dropped, ' ' -> '-'."""
    return re.sub(r'[^\w\- ]', '', text.lower()).replace(' ', '-')


def _inline_text(token) -> str:
    """The text of an inline token as rendered: text and code spans, markup dropped."""
    return ''.join(c.content for c in token.children or []
                   if c.type in ('text', 'code_inline', 'html_inline'))


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a page, repeated headings numbered as GitHub numbers them."""
    tokens = PARSER.parse(path.read_text(encoding='utf-8'))
    seen: dict[str, int] = {}
    out = set()
    for i, token in enumerate(tokens):
        if token.type != 'heading_open':
            continue
        slug = github_slug(_inline_text(tokens[i + 1]))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f'{slug}-{n}')
    return out


def links(path: Path) -> list[tuple[int, str]]:
    """(line, target) of every link and image of a page."""
    out = []
    for token in PARSER.parse(path.read_text(encoding='utf-8')):
        if token.type != 'inline':
            continue
        line = token.map[0] + 1 if token.map else 0
        for child in token.children or []:
            if child.type == 'link_open':
                out.append((line, child.attrs.get('href', '')))
            elif child.type == 'image':
                out.append((line, child.attrs.get('src', '')))
    return out


def broken_links(path: Path) -> list[str]:
    """One line per link of ``path`` that does not resolve."""
    problems = []
    for line, target in links(path):
        url = urlsplit(target)
        if url.scheme or url.netloc:                   # http(s), mailto, ws: not ours to check
            continue
        where = f'{path.relative_to(ROOT)}:{line}: {target}'
        dest = (path.parent / unquote(url.path)).resolve() if url.path else path
        if not dest.is_relative_to(ROOT):
            problems.append(f'{where}: leaves the repository')
        elif not dest.exists():
            problems.append(f'{where}: no such file')
        elif url.fragment:
            if dest.suffix != '.md':
                problems.append(f'{where}: an anchor into a file that is not Markdown')
            elif unquote(url.fragment) not in anchors(dest):
                problems.append(f'{where}: no heading #{url.fragment} in '
                                f'{dest.relative_to(ROOT)}')
    return problems


@pytest.mark.parametrize('page', pages(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_anchor_resolves(page):
    assert not broken_links(page), '\n'.join(broken_links(page))


def test_the_pages_checked_include_the_docs():
    names = {str(p.relative_to(ROOT)) for p in pages()}
    assert {'README.md', 'CHANGELOG.md', 'docs/results.md',
            'tvc_canopen_driver/README.md'} <= names


@pytest.mark.parametrize('heading, slug', [
    ('The law as printed diverges', 'the-law-as-printed-diverges'),
    ('Checking a drive: `tvc conformance`', 'checking-a-drive-tvc-conformance'),
    ('What a campaign writes (`--out DIR`)', 'what-a-campaign-writes---out-dir'),
    ('The campaign of `campaigns/robust-dispersion.yaml`',
     'the-campaign-of-campaignsrobust-dispersionyaml'),
    ('Building with colcon, `ros2 run` and the launch file',
     'building-with-colcon-ros2-run-and-the-launch-file'),
    ('snake_case stays, Ünïcode too', 'snake_case-stays-ünïcode-too'),
])
def test_slugs_follow_github(heading, slug, tmp_path):
    page = tmp_path / 'page.md'
    page.write_text(f'# {heading}\n\n## {heading}\n', encoding='utf-8')
    assert anchors(page) == {slug, f'{slug}-1'}


def test_a_broken_link_or_anchor_is_found(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], 'ROOT', tmp_path)
    (tmp_path / 'other.md').write_text('# Present\n', encoding='utf-8')
    page = tmp_path / 'page.md'
    page.write_text('# Page\n\n[ok](other.md#present) [self](#page) [web](https://example.org)\n'
                    '| a | b |\n|---|---|\n| [gone](missing.md) | ![](other.md#absent) |\n'
                    '[out](../../etc/passwd)\n\n```\n[code](not-a-link.md)\n```\n',
                    encoding='utf-8')
    problems = broken_links(page)
    assert [p.split(': ', 1)[1] for p in problems] == [
        'missing.md: no such file',
        'other.md#absent: no heading #absent in other.md',
        '../../etc/passwd: leaves the repository'], problems
