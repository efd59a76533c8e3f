"""Launch arguments: described, used, and declared wherever the docs pass them.

What ``ros2 launch --show-args`` prints comes from ``description``; the rig launch's
lifecycle bring-up, namespace and on_exit shutdown are checked too.

launch_ros is not installable from PyPI here, so the XML is parsed as launch's XML frontend
reads it: ``<arg name default description>``, ``$(var NAME)`` substitutions, ``<let>``.
"""

from __future__ import annotations

from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest

pytestmark = pytest.mark.pure

ROOT = Path(__file__).resolve().parent.parent
LAUNCH_DIR = ROOT / 'fdtsmc_ros' / 'launch'
LAUNCH = sorted(LAUNCH_DIR.glob('*.launch.xml'))
NODE_TAGS = ('node', 'lifecycle_node')


def _args(root: ET.Element) -> dict[str, ET.Element]:
    return {a.get('name'): a for a in root.iter('arg')}


def _uses(path: Path) -> set[str]:
    return set(re.findall(r'\$\(var (\w+)\)', path.read_text()))


def _nodes(root: ET.Element) -> list[ET.Element]:
    return [e for e in root.iter() if e.tag in NODE_TAGS]


def test_the_launch_files_are_found() -> None:
    assert {p.name for p in LAUNCH} == {'rig.launch.xml', 'sim.launch.xml', 'tora_sim.launch.xml'}


@pytest.mark.parametrize('path', LAUNCH, ids=lambda p: p.name)
def test_every_argument_has_a_description_and_a_default(path: Path) -> None:
    args = _args(ET.parse(path).getroot())
    assert args
    for name, arg in args.items():
        text = (arg.get('description') or '').strip()
        assert len(text) >= 10, f'{path.name}: argument {name} has no useful description'
        assert arg.get('default') is not None, f'{path.name}: {name} has no default'


@pytest.mark.parametrize('path', LAUNCH, ids=lambda p: p.name)
def test_every_substitution_is_declared_and_every_argument_used(path: Path) -> None:
    root = ET.parse(path).getroot()
    declared = set(_args(root)) | {e.get('name') for e in root.iter('let')}
    used = _uses(path)
    assert used <= declared, f'{path.name}: undeclared {sorted(used - declared)}'
    assert set(_args(root)) <= used, f'{path.name}: unused {sorted(set(_args(root)) - used)}'


@pytest.mark.parametrize('path', LAUNCH, ids=lambda p: p.name)
def test_every_node_is_namespaced_and_the_loop_ends_the_launch(path: Path) -> None:
    root = ET.parse(path).getroot()
    assert 'namespace' in _args(root)
    for node in _nodes(root):
        assert node.get('namespace') == '$(var namespace)', (path.name, node.get('exec'))
        if node.get('exec') in ('can_bridge_node', 'controller_node', 'sim_node', 'rig_node'):
            assert node.get('on_exit') == 'shutdown', (path.name, node.get('exec'))


def test_the_rig_launch_has_swing_up_bag_dir_namespace_and_a_managed_bridge() -> None:
    root = ET.parse(LAUNCH_DIR / 'rig.launch.xml').getroot()
    assert {'swing_up', 'bag_dir', 'namespace', 'params', 'record', 'realtime'} <= set(_args(root))
    bridges = [n for n in _nodes(root) if n.get('exec') == 'can_bridge_node']
    assert len(bridges) == 1
    assert bridges[0].tag == 'lifecycle_node' and bridges[0].get('autostart') == 'true'
    # swing_up:=true sets the controller's parameter after the params file (so it wins)
    controllers = [n for n in _nodes(root) if n.get('exec') == 'controller_node']
    on = [n for n in controllers if n.get('if') == '$(var swing_up)']
    assert len(on) == 1
    params = list(on[0].iter('param'))
    assert params[-1].get('name') == 'swing_up' and params[-1].get('value') == 'true'
    assert params[0].get('from') == '$(var params)'
    # the recorder writes to bag_dir when one is given
    named = [
        n
        for n in _nodes(root)
        if n.get('exec') == 'recorder_node'
        and any(
            p.get('name') == 'output' and p.get('value') == '$(var bag_dir)'
            for p in n.iter('param')
        )
    ]
    assert len(named) == 1
    # the bridge and the controller ask for real time unless realtime:=false (issue 21)
    assert _args(root)['realtime'].get('default') == 'true'
    for node in [*bridges, *controllers]:
        rt = [p for p in node.iter('param') if p.get('name') == 'realtime']
        assert [p.get('value') for p in rt] == ['$(var realtime)'], node.get('exec')
    # with it, the bridge (composed: the whole loop) on the second core unless told
    # otherwise: the figure the bench's composed chain is measured in (issue 24)
    assert _args(root)['realtime_cpus'].get('default') == '1'
    rigs = [n for n in _nodes(root) if n.get('exec') == 'rig_node']
    assert len(rigs) == 2
    for node in [*bridges, *rigs]:
        cpus = [p.get('value') for p in node.iter('param') if p.get('name') == 'realtime_cpus']
        assert cpus == ["'$(var realtime_cpus)'"], node.get('exec')  # a string, quoted


def test_the_rig_launch_composes_bridge_and_controller_by_default() -> None:
    """composed:=true (default): one rig_node, self-configuring, as the two nodes are set."""
    root = ET.parse(LAUNCH_DIR / 'rig.launch.xml').getroot()
    assert _args(root)['composed'].get('default') == 'true'
    (one,) = [g for g in root.iter('group') if g.get('if') == '$(var composed)']
    (two,) = [g for g in root.iter('group') if g.get('unless') == '$(var composed)']
    composed = _nodes(one)
    assert [n.get('exec') for n in composed] == ['rig_node', 'rig_node']
    assert {n.get('exec') for n in _nodes(two)} == {'can_bridge_node', 'controller_node'}
    for node in composed:
        params = {p.get('name'): p.get('value') for p in node.iter('param') if p.get('name')}
        assert params['autostart'] == 'true' and params['realtime'] == '$(var realtime)'
        assert next(node.iter('param')).get('from') == '$(var params)'
        assert node.get('name') is None  # a name would rename both nodes of the process
    on = [n for n in composed if n.get('if') == '$(var swing_up)']
    assert len(on) == 1 and list(on[0].iter('param'))[-1].get('name') == 'swing_up'


def _readme_launches() -> list[tuple[str, list[str]]]:
    """Every ``ros2 launch fdtsmc_ros FILE a:=b ...`` in README.md and docs/, with its args."""
    found = []
    texts = [ROOT / 'README.md', *sorted((ROOT / 'docs').rglob('*.md'))]
    for path in texts:
        for m in re.finditer(
            r'ros2 launch fdtsmc_ros (\S+\.launch\.xml)([^\n`]*)', path.read_text()
        ):
            names = re.findall(r'(?<![\w-])(\w+):=', m.group(2))
            found.append((m.group(1), names))
    return found


def test_every_argument_the_docs_pass_is_declared() -> None:
    launches = _readme_launches()
    assert launches
    for file, names in launches:
        declared = set(_args(ET.parse(LAUNCH_DIR / file).getroot()))
        assert set(names) <= declared, f'{file}: {sorted(set(names) - declared)} not declared'


def test_readme_swing_up_argument_exists() -> None:
    """The README's ``swing_up:=true`` (with rig.launch.xml) is a declared argument there."""
    text = (ROOT / 'README.md').read_text()
    assert 'swing_up:=true' in text
    assert 'swing_up' in _args(ET.parse(LAUNCH_DIR / 'rig.launch.xml').getroot())


def _declared_defaults() -> dict[str, dict[str, object]]:
    """Each of our executables' parameter defaults (their types are what rclpy accepts)."""
    from fdtsmc_ros.can.bridge_config import BRIDGE_PARAMS
    from fdtsmc_ros.control.config import CONTROLLER_PARAMS
    from fdtsmc_ros.nodes import controller_node

    bridge = {p.name: p.default for p in BRIDGE_PARAMS}
    controller = {p.name: p.default for p in CONTROLLER_PARAMS}
    controller.update({n: v for n, (v, _) in controller_node.NODE_PARAMS.items()})
    return {
        'can_bridge_node': bridge,
        'controller_node': controller,
        'rig_node': {**controller, **bridge},  # a launch <param> reaches both nodes
    }


def _same_kind(value: object, default: object) -> bool:
    """The type check rclpy makes, after the nodes' widening (an integer for a float is taken)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return type(value) is type(default)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    return type(value) is type(default)


@pytest.mark.parametrize('path', LAUNCH, ids=lambda p: p.name)
def test_every_param_the_launch_sets_has_the_type_the_node_declares(path: Path) -> None:
    """As launch_ros evaluates a substituted <param value>: as YAML, so '1' is an integer.

    rclpy refuses an override whose type differs from the declared default's, so a string
    parameter set from an argument must be quoted in the file, or the node will not start.
    """
    import yaml

    root = ET.parse(path).getroot()
    defaults = {name: arg.get('default', '') for name, arg in _args(root).items()}
    tables = _declared_defaults()
    checked = 0
    for node in _nodes(root):
        table = tables.get(node.get('exec'))
        if table is None:
            continue
        for param in node.iter('param'):
            name, text = param.get('name'), param.get('value')
            if name is None or text is None or name not in table:
                continue
            text = re.sub(r'\$\(var (\w+)\)', lambda m: defaults[m.group(1)], text)
            value = yaml.safe_load(text)
            assert _same_kind(value, table[name]), (path.name, node.get('exec'), name, value)
            checked += 1
    if path.name == 'rig.launch.xml':
        assert checked >= 8  # realtime, realtime_cpus, autostart, swing_up on its nodes
