"""The README and docs/ stay true to the code: Quick start, links, the parameter reference, CI."""

from __future__ import annotations

from pathlib import Path
import re

import pytest

from fdtsmc_ros.can.bridge_config import BRIDGE_PARAMS
from fdtsmc_ros.cli import docs
from fdtsmc_ros.cli.main import SUBCOMMANDS
from fdtsmc_ros.control.config import CONTROLLER_PARAMS, SIM_PARAMS
from fdtsmc_ros.nodes import controller_node, player_node, recorder_node

pytestmark = pytest.mark.pure

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / 'README.md').read_text()
DOCS = ROOT / 'docs'
REFERENCE = DOCS / 'reference' / 'parameters.md'
LINK = re.compile(r'\]\(([^)#:\s]+)(?:#[^)]*)?\)')  # a relative link, without its anchor

HISTORY = [
    r'\bthis session\b',
    r'\banother session\b',
    r"\bother engineers?('s)?\b",
    r'\bat commit [0-9a-f]{7}',
    r'\b(I|we|We) (gave|tried|ran|measured|found|chose|fixed)\b',
    r'\b(until|since) 20\d\d-\d\d-\d\d\b',
    r'\bbefore this (step|change|fix)\b',
]


def test_quick_start_has_exactly_two_one_line_commands():
    section = README.split('## Quick start', 1)[1]
    block = re.search(r'```\n(.*?)```', section, re.S).group(1)
    lines = [line for line in block.splitlines() if line.strip()]
    assert lines == ['make demo', 'make test']


def test_ci_runs_the_readme_test_command_in_a_namespace():
    ci = (ROOT / '.ci' / 'run').read_text()
    assert 'Quick start' in ci and 'sed -n 2p' in ci
    assert "unshare -n sh -c 'ip link set lo up" in ci
    assert 'ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST' in ci
    make = (ROOT / 'Makefile').read_text()
    assert 'scripts/netns $(PY) -m pytest' in make


def _sections(text: str) -> dict[str, str]:
    """``## executable (`/node`)`` heading -> that section's text."""
    parts = re.split(r'^## (\w+) \(`/\w+`\)$', text, flags=re.M)
    return dict(zip(parts[1::2], parts[2::2]))


def _tables() -> dict[str, list[tuple[str, object, str]]]:
    """Every node's parameters from the code: name, default, bounds (range, rule)."""

    def rows(params):
        out = []
        for p in params:
            bounds = [] if p.low is None else [f'[{p.low:g}, {p.high:g}]']
            if p.rule is not None and f'in {bounds[0] if bounds else ""}' != p.rule.text:
                bounds.append(p.rule.text)
            out.append((p.name, p.default, '; '.join(bounds)))
        return out

    def fixed(params):
        return [(name, default, '') for name, (default, _) in params.items()]

    return {
        'controller_node': rows(CONTROLLER_PARAMS) + fixed(controller_node.NODE_PARAMS),
        'sim_node': rows(SIM_PARAMS),
        'can_bridge_node': rows(BRIDGE_PARAMS),
        'recorder_node': fixed(recorder_node.PARAMS),
        'player_node': fixed(player_node.PARAMS),
    }


def test_every_node_parameter_is_in_the_reference_with_its_default_and_bounds():
    sections = _sections(REFERENCE.read_text())
    tables = _tables()
    assert sorted(sections) == sorted(tables)
    wrong = []
    for exe, params in tables.items():
        rows = {
            m.group(1): (m.group(2), m.group(3).strip())
            for m in re.finditer(r'^\| `(\w+)` \| `(.*?)` \| ([^|]*) \|', sections[exe], re.M)
        }
        for name, default, bounds in params:
            if rows.get(name) != (repr(default), bounds):
                wrong.append(f'{exe} {name}: page {rows.get(name)}, code {(repr(default), bounds)}')
        wrong += [f'{exe} {name}: not in the code' for name in set(rows) - {p[0] for p in params}]
    assert wrong == []


def test_the_committed_reference_is_what_the_code_gives():
    assert docs.stale_reference(DOCS / 'reference') == [], 'run `fdtsmc docs`'


def test_readme_is_a_newcomers_page_whose_links_resolve():
    assert len(README.encode()) < 10_000, 'reference belongs in docs/, not the README'
    links = LINK.findall(README)
    assert 'docs/index.md' in links
    assert [link for link in links if not (ROOT / link).is_file()] == []


def _pages() -> set[Path]:
    return {p.resolve() for p in DOCS.rglob('*.md')}


def test_every_docs_page_is_reachable_from_the_index():
    seen, todo = set(), [(DOCS / 'index.md').resolve()]
    while todo:
        page = todo.pop()
        if page in seen or page.suffix != '.md' or not page.is_file():
            continue
        seen.add(page)
        todo += [(page.parent / link).resolve() for link in LINK.findall(page.read_text())]
    assert sorted(str(p.relative_to(DOCS.resolve())) for p in _pages() - seen) == []


def test_docs_links_resolve_inside_docs():
    broken = []
    docs_dir = DOCS.resolve()
    for page in sorted(_pages()):
        for link in LINK.findall(page.read_text()):
            target = (page.parent / link).resolve()
            if not target.exists() or not target.is_relative_to(docs_dir):
                broken.append(f'{page.relative_to(docs_dir)}: {link}')
    assert broken == []


def test_no_page_narrates_history():
    found = []
    for page in sorted(_pages() | {(ROOT / 'README.md').resolve()}):
        text = page.read_text()
        for pattern in HISTORY:
            found += [f'{page.name}: {m.group(0)!r}' for m in re.finditer(pattern, text)]
    assert found == []


def test_readme_commands_exist():
    used = set(re.findall(r'^fdtsmc ([a-z-]+)', README, re.M))
    assert used and used <= set(SUBCOMMANDS), used - set(SUBCOMMANDS)
