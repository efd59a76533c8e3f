"""Params files read once for the whole package, the way rcl reads them (no rclpy).

A ROS 2 params file maps node names to ``ros__parameters`` blocks. rcl applies to a node
every block whose key matches the node's fully qualified name, wildcards included (``*`` is
one name token, ``**`` any number of them: ``/**``, ``/**/name``, ``/rig/*``), nested
YAML keys being namespaces (``rig: {ctl: {ros__parameters: ...}}`` is ``/rig/ctl``), nested
mappings inside a block being dotted names (``a: {b: 1}`` is ``a.b``), later blocks and
later files overriding earlier ones.

The shipped files key their blocks ``/**/NODE`` (the node in any namespace), so a launch
with ``namespace:=r1`` or ``-r __ns:=/r1`` finds them. Tools that read a file for one node
(``section``) and tools that write one (``block``) go through this module too, so they
agree with rcl whichever way a user keyed the file, and a file they rewrite keeps its
key style (``key_prefix``).

Why one reader: the nodes (before rclpy builds them, so a misspelt configuration stops a node
before it opens anything), the bag replay, the tuner and the studies must agree on what a
file gives a node, and none of them may fall back on defaults without a word: a file with
no block for the node, or a name the node does not have in a block that names it, is an
error naming the file, the block and the nearest valid name.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
import difflib
from pathlib import Path
from typing import Any

import yaml

from fdtsmc_ros.params.rules import ParameterError

PARAMS_KEY = 'ros__parameters'
# Parameters every rclpy node declares by itself: accepted in every node's block.
ROS_OWN_PARAMS = ('use_sim_time', 'start_type_description_service')


class ParamsFileError(ParameterError):
    """A params file that cannot configure the node; one line naming file, block and fix."""

    def __init__(self, message: str, path: str | Path = '') -> None:
        ValueError.__init__(self, message)
        self.name = 'params file'
        self.rule = message
        self.value = str(path)

    def __reduce__(self) -> tuple[type[ParamsFileError], tuple[str, str]]:  # type: ignore[override]
        # rebuilt from its own two parts (ParameterError's three would not fit __init__)
        return (type(self), (self.rule, str(self.value)))


@dataclass(frozen=True)
class Section:
    """One ``ros__parameters`` block: its node key (nested keys joined by '/'), flat values."""

    key: str
    values: dict[str, Any]
    path: tuple[str, ...] = ()  # the YAML keys leading to the block, as in the file

    @property
    def tokens(self) -> list[str]:
        return _tokens(self.key)

    @property
    def wildcard(self) -> bool:
        """The last name is a wildcard (``/**``, ``/rig/*``): a block shared by several nodes.

        A name in it that this node lacks is another node's, not a misspelling.
        """
        t = self.tokens
        return bool(t) and '*' in t[-1]

    def matches(self, fqn: str) -> bool:
        return matches(self.key, fqn)


@dataclass
class NodeParams:
    """What a params file (or several, and ``-p``) give one node, as rcl merges them."""

    fqn: str
    values: dict[str, Any] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)  # name -> where it was given
    own: set[str] = field(default_factory=set)  # from a block that names the node, or -p
    sections: list[str] = field(default_factory=list)  # "'key' in path" of each block taken

    @property
    def shared(self) -> set[str]:
        """Names only wildcard blocks gave: left to the nodes that have them."""
        return set(self.values) - self.own

    def update(self, other: NodeParams) -> None:
        """Merge a later file's (or ``-p``'s) contribution: later wins, as in rcl."""
        self.values.update(other.values)
        self.sources.update(other.sources)
        self.own |= other.own
        self.sections += other.sections

    def unknown(self, known: Iterable[str]) -> list[str]:
        """The node's own names (not wildcard-only ones) that ``known`` lacks, sorted."""
        allowed = set(known) | set(ROS_OWN_PARAMS)
        return sorted(n for n in self.own if n not in allowed)

    def check_known(self, known: Iterable[str], node: str | None = None) -> None:
        """ParamsFileError naming the first unknown own name, where it is and the nearest."""
        known = list(known)
        bad = self.unknown(known)
        if bad:
            who = node or name_of(self.fqn)
            raise ParamsFileError(unknown_message(who, bad, known, self.sources))


@dataclass(frozen=True)
class ParamsFile:
    """A params file read and split into its blocks, in file order."""

    path: Path
    data: dict[str, Any]
    sections: tuple[Section, ...]

    def matching(self, fqn: str) -> list[Section]:
        return [s for s in self.sections if s.matches(fqn)]

    def for_node(self, node: str, required: bool = True) -> NodeParams:
        """The blocks for ``node`` (a name or a fully qualified name) merged in file order.

        ``required``: a file with no block for the node is a ParamsFileError naming the
        file, its blocks and the nearest name (difflib), never the node's defaults.
        """
        fqn = as_fqn(node)
        got = NodeParams(fqn)
        for s in self.matching(fqn):
            where = f"the '{s.key}' section of {self.path}"
            got.values.update(s.values)
            got.sources.update(dict.fromkeys(s.values, where))
            if not s.wildcard:
                got.own |= set(s.values)
            got.sections.append(f"'{s.key}' in {self.path}")
        if required and not got.sections:
            raise ParamsFileError(self.no_section_message(fqn), self.path)
        return got

    def no_section_message(self, fqn: str) -> str:
        """One line: the file, the node, the file's blocks, the nearest to the node's name."""
        keys = [s.key for s in self.sections]
        if not keys:
            return (
                f'params file {self.path} has no {PARAMS_KEY} section at all '
                f'(a params file reads "{name_of(fqn)}:\\n  {PARAMS_KEY}:\\n    name: value")'
            )
        name = name_of(fqn)
        same = [k for k in keys if (_tokens(k) or [''])[-1] == name]
        near = nearest(name, keys, key=lambda k: (_tokens(k) or [''])[-1])
        if same:  # the node's name, another namespace: a plain key is the root node only
            where = '/' + '/'.join(_tokens(same[-1])[:-1])
            hint = (
                f"section '{same[-1]}' is node {as_fqn(name, where)} only; key it "
                f"'/**/{name}' (any namespace) or '{fqn}'"
            )
        elif near is not None:
            hint = f"did you mean '{_respelt(near, name_of(fqn))}' for section '{near}'?"
        else:
            hint = f"name a section '{name_of(fqn)}' or '/**'"
        return (
            f'params file {self.path} has no section for node {fqn} (its sections: '
            f'{", ".join(keys)}); {hint}'
        )


def load_yaml(path: str | Path, what: str = 'params file') -> dict[str, Any]:
    """The file's YAML mapping (empty file: {}); ParamsFileError with a one-line reason."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        why = getattr(exc, 'strerror', None) or str(exc).splitlines()[0]
        raise ParamsFileError(f'cannot read {what} {p}: {why}', p) from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParamsFileError(
            f'{what} {p} is not a params file (a mapping of node names, got {type(data).__name__})',
            p,
        )
    return data


def read(path: str | Path, what: str = 'params file') -> ParamsFile:
    """Read and split a params file; ParamsFileError (one line) if it cannot be read."""
    data = load_yaml(path, what)
    return ParamsFile(Path(path), data, tuple(split(data)))


def node_params(path: str | Path, node: str, required: bool = True) -> NodeParams:
    """What the file at ``path`` gives ``node``; see ParamsFile.for_node."""
    return read(path).for_node(node, required)


def from_data(data: dict[str, Any], path: str | Path = '<params>') -> ParamsFile:
    """A params file's mapping already read (or built) as a ParamsFile; ``path`` names it."""
    if not isinstance(data, dict):
        raise ParamsFileError(
            f'{path} is not a params file (a mapping of node names, got {type(data).__name__})',
            path,
        )
    return ParamsFile(Path(path), data, tuple(split(data)))


def section(
    source: str | Path | dict[str, Any] | ParamsFile, node: str, required: bool = True
) -> dict[str, Any]:
    """The flat values a params file gives ``node``, however its blocks are keyed.

    The one lookup for tools that read a file for one node (replay, tuner, studies,
    identify, rig check): plain ``name``, ``/**/name``, ``/ns/name``, ``/**`` and nested
    keys all count, merged as rcl merges them (file order, later blocks win; see
    ParamsFile.for_node). ``node`` is a fully qualified name ('/r1/fdtsmc_controller') or a
    bare name, taken in the one namespace the file names it in (`namespace_of`).
    ``required``: no block for the node is a ParamsFileError naming file and blocks.
    """
    pf = source if isinstance(source, ParamsFile) else _params_file(source)
    return dict(pf.for_node(namespace_of(pf, node), required).values)


def namespace_of(pf: ParamsFile, node: str) -> str:
    """``node`` as a fully qualified name, a bare name in the one namespace the file uses.

    A name starting with '/' is taken as is; a bare one is put in the namespace of the
    file's blocks that name it without wildcards (the root when none do). A file naming it
    in several namespaces ('/r1/ctl' and '/r2/ctl') is a ParamsFileError: which rig a tool
    should read is the user's to say.
    """
    if node.startswith('/'):
        return node
    spaces = sorted(
        {
            '/' + '/'.join(s.tokens[:-1])
            for s in pf.sections
            if s.tokens and s.tokens[-1] == node and not any('*' in t for t in s.tokens)
        }
    )
    if len(spaces) > 1:
        raise ParamsFileError(
            f'params file {pf.path} has sections for {node} in several namespaces '
            f'({", ".join(spaces)}): name the node in full, e.g. {as_fqn(node, spaces[0])}',
            pf.path,
        )
    return as_fqn(node, spaces[0] if spaces else '/')


# --------------------------------------------------------------------------- writing


def key_prefix(data: dict[str, Any]) -> str:
    """How the file keys its nodes: '' (plain ``name:``), '/**/', '/r1/', ...

    The prefix every block naming one node (its last name no wildcard) shares; '/**/' (the
    node in any namespace, as the shipped files) for a file with none, or with several
    styles. A tool adding a block to a user's file writes it in that file's style.
    """
    prefixes = {s.key[: len(s.key) - len(s.tokens[-1])] for s in split(data) if _own(s)}
    return prefixes.pop() if len(prefixes) == 1 else '/**/'


def node_key(data: dict[str, Any], node: str) -> str:
    """The top-level key of ``node``'s own block in ``data``; a new one in its style if none.

    Own: the block's last name is the node's (not ``/**``); the last such block matching
    the node (the one that wins in rcl's merge). A nested block (``rig: {ctl: ...}``) is
    refused with a ParamsFileError: the writers edit top-level blocks only.
    """
    own = _own_section(data, node)
    if own is None:
        return key_prefix(data) + _bare(node)
    if len(own.path) != 1:
        raise ParamsFileError(
            f"the block for {node} is nested ('{': '.join(own.path)}'): write it as one key, "
            f"'{own.key}:'"
        )
    return own.path[0]


def block(data: dict[str, Any], node: str) -> dict[str, Any]:
    """``node``'s own ``ros__parameters`` mapping in ``data``, to write into in place.

    An existing block keeps its key (a plain file stays plain, a ``/**/`` file ``/**/``); a
    missing one is added at the end under `node_key` (the file's style, '/**/' in a new
    file). A ``ros__parameters:`` left empty in the file becomes an empty mapping.
    """
    key = node_key(data, node)
    entry = data.get(key)
    if not isinstance(entry, dict):
        entry = data[key] = {}
    params = entry.get(PARAMS_KEY)
    if not isinstance(params, dict):
        params = entry[PARAMS_KEY] = {}
    return params


def document(values: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """A new params file's mapping: one ``/**/NODE`` block per node of ``values``, in order.

    ``/**/`` (the node in any namespace) as the shipped files, so a file a tool writes from
    nothing also loads under ``-r __ns:=/r1`` or a launch's ``namespace:=``.
    """
    data: dict[str, Any] = {}
    for node, params in values.items():
        block(data, node).update(params)
    return data


def _own(s: Section) -> bool:
    return bool(s.tokens) and '*' not in s.tokens[-1]


def _bare(node: str) -> str:
    return name_of(node) if node.startswith('/') else node


def _own_section(data: dict[str, Any], node: str) -> Section | None:
    pf = from_data(data)
    fqn = namespace_of(pf, node)
    own = [s for s in pf.matching(fqn) if _own(s)]
    return own[-1] if own else None


def _params_file(source: str | Path | dict[str, Any]) -> ParamsFile:
    return from_data(source) if isinstance(source, dict) else read(source)


def split(data: dict[str, Any]) -> list[Section]:
    """Every ``ros__parameters`` block of a params file's mapping, in file order."""
    out: list[Section] = []

    def walk(node: object, keys: list[str]) -> None:
        if not isinstance(node, dict):
            return
        for k, v in node.items():
            if k == PARAMS_KEY:
                values = flatten(v) if isinstance(v, dict) else {}
                out.append(Section('/'.join(keys), values, tuple(keys)))
            else:
                walk(v, [*keys, str(k)])

    walk(data, [])
    return out


def flatten(params: dict[str, Any], prefix: str = '') -> dict[str, Any]:
    """Rcl's names for nested mappings: ``a: {b: 1}`` is parameter ``a.b``."""
    out: dict[str, Any] = {}
    for k, v in params.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def matches(pattern: str, fqn: str) -> bool:
    """Rcl's rule for a block's key against a node's name (both may omit the leading '/')."""
    return _matches(_tokens(pattern), _tokens(fqn))


def as_fqn(node: str, namespace: str = '/') -> str:
    """``name`` under ``namespace`` as '/ns/name'; a name starting with '/' is taken as is."""
    if node.startswith('/'):
        return node
    ns = namespace if namespace.startswith('/') else '/' + namespace
    return ns.rstrip('/') + '/' + node


def name_of(fqn: str) -> str:
    """The node's own name, the last token of its fully qualified name."""
    return fqn.rstrip('/').rsplit('/', 1)[-1]


def nearest(
    word: str,
    candidates: Iterable[str],
    key: Callable[[str], str] = lambda c: c,
    cutoff: float = 0.6,
) -> str | None:
    """The candidate closest to ``word`` (difflib ratio >= cutoff), else None."""
    pool = {key(c): c for c in candidates}
    close = difflib.get_close_matches(word, list(pool), n=1, cutoff=cutoff)
    return pool[close[0]] if close else None


def unknown_message(
    node: str, names: list[str], known: Iterable[str], sources: dict[str, str] | None = None
) -> str:
    """One line: the first unknown name, where it was given, and the closest known name."""
    close = nearest(names[0], sorted(known))
    hint = f"did you mean '{close}'?" if close else 'see --help for the parameters'
    where = (sources or {}).get(names[0])
    at = f' in {where}' if where else ''
    more = f' (and {len(names) - 1} more: {", ".join(names[1:])})' if len(names) > 1 else ''
    return f"{node}: unknown parameter '{names[0]}' ({hint}){at}{more}"


def _respelt(key: str, name: str) -> str:
    """``key`` with its last token replaced by ``name`` (the section as it should read)."""
    head, sep, _ = key.rpartition('/')
    return f'{head}{sep}{name}'


def _tokens(name: str) -> list[str]:
    return [t for t in name.split('/') if t]


def _matches(pattern: list[str], name: list[str]) -> bool:
    """``*`` is one name token, ``**`` any number of them (none included)."""
    if not pattern:
        return not name
    head, rest = pattern[0], pattern[1:]
    if head == '**':
        return any(_matches(rest, name[i:]) for i in range(len(name) + 1))
    return bool(name) and head in ('*', name[0]) and _matches(rest, name[1:])
