"""Launch descriptions (for colcon installs) agree with the console scripts and config files.

``launch`` is not installable from PyPI, so the XML is parsed and checked here instead.
"""

from __future__ import annotations

from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest
import yaml

from fdtsmc_ros.params import files

pytestmark = pytest.mark.pure

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = sorted((ROOT / 'launch').glob('*.launch.xml'))
NODE_NAMES = {
    'sim_node': 'cartpole_sim',
    'controller_node': 'fdtsmc_controller',
    'recorder_node': 'mcap_recorder',
    'can_bridge_node': 'can_bridge',
    'player_node': 'bag_player',
}
# A process of several nodes takes no name (a name would rename every node in it).
COMPOSED = {'rig_node': ('can_bridge', 'fdtsmc_controller')}


def node_names(node: ET.Element) -> tuple[str, ...]:
    """The nodes a launch element starts, as rcl names them."""
    exe = node.get('exec')
    if exe in COMPOSED:
        assert node.get('name') is None, f'{exe} holds several nodes: a name renames them all'
        return COMPOSED[exe]
    assert node.get('name') == NODE_NAMES[exe]
    return (node.get('name'),)


def console_scripts() -> dict[str, str]:
    text = (ROOT / 'setup.py').read_text()
    return dict(re.findall(r"'(\w+) = (fdtsmc_ros[\w.]+:main)'", text))


def test_there_are_launch_files():
    assert {p.name for p in LAUNCH} >= {'sim.launch.xml', 'tora_sim.launch.xml'}


@pytest.mark.parametrize('path', LAUNCH, ids=lambda p: p.name)
def test_launch_nodes_exist_and_params_resolve(path: Path):
    root = ET.parse(path).getroot()
    assert root.tag == 'launch'
    args = {a.get('name'): a.get('default') for a in root.iter('arg')}
    scripts = console_scripts()
    nodes = [e for e in root.iter() if e.tag in ('node', 'lifecycle_node')]
    assert nodes
    for node in nodes:
        assert node.get('pkg') == 'fdtsmc_ros'
        exe = node.get('exec')
        assert exe in scripts, f'{path.name}: {exe} is not a console script'
        module = scripts[exe].split(':')[0]
        assert (ROOT / (module.replace('.', '/') + '.py')).exists()
        names = node_names(node)
        for param in node.iter('param'):
            source = param.get('from')
            if source is None:  # one parameter set by a launch argument (e.g. swing_up)
                assert param.get('name') and param.get('value') is not None
                continue
            m = re.fullmatch(r'\$\(var (\w+)\)', source)
            if m:
                source = args[m.group(1)]
            m = re.fullmatch(r'\$\(find-pkg-share fdtsmc_ros\)/(.+)', source)
            assert m, source
            cfg = ROOT / m.group(1)
            assert cfg.exists(), cfg
            # the node's own block, as rcl finds it (plain, /**/ or /ns/ keys alike)
            for name in names:
                own = files.node_params(cfg, name, required=False).own
                assert own, f'{cfg.name} has no section for {name}'


def test_setup_installs_launch_and_config():
    text = (ROOT / 'setup.py').read_text()
    assert "glob(PACKAGE + '/launch/*.xml')" in text
    assert "glob(PACKAGE + '/config/*.yaml')" in text
    assert "package_data={PACKAGE: ['config/*.yaml', 'config/*.json', 'launch/*.xml']}" in text
    assert "'resource/' + PACKAGE" in text
    cfg = (ROOT / 'setup.cfg').read_text()
    assert 'install_scripts=$base/lib/fdtsmc_ros' in cfg


def _rig_launch_nodes() -> list[str]:
    root = ET.parse(ROOT / 'launch' / 'rig.launch.xml').getroot()
    names = {n for e in root.iter() if e.tag in ('node', 'lifecycle_node') for n in node_names(e)}
    assert names == {'can_bridge', 'fdtsmc_controller', 'mcap_recorder'}
    return sorted(names)


def _loads_in_the_rig_launch(path: Path, namespace: str = '/') -> None:
    """Every node of rig.launch.xml finds its own section in ``path``, in ``namespace``.

    The controller's and the bridge's names are ones they know, their values ones their
    rules accept (as the nodes check them at start).
    """
    from fdtsmc_ros.can.bridge_config import BRIDGE_PARAM_NAMES, bridge_config
    from fdtsmc_ros.control.config import PARAM_NAMES, controller_config
    from fdtsmc_ros.params.files import as_fqn, node_params

    for name in _rig_launch_nodes():
        got = node_params(path, as_fqn(name, namespace))  # raises, naming the file, if none
        assert got.own, f'{path.name}: {name} has an empty section'
    ctl = node_params(path, as_fqn('fdtsmc_controller', namespace))
    ctl.check_known(PARAM_NAMES)
    controller_config(ctl.values)
    bridge = node_params(path, as_fqn('can_bridge', namespace))
    bridge.check_known(BRIDGE_PARAM_NAMES)
    bridge_config({**bridge.values, 'interface': 'virtual'})


# every params file the package ships (rig_family.yaml is the family's ranges, not params)
SHIPPED = sorted(p.name for p in (ROOT / 'config').glob('*.yaml') if p.name != 'rig_family.yaml')


def test_the_shipped_params_files_are_found() -> None:
    """The glob above found them: an empty list would skip the test below without a word."""
    assert {'rig.yaml', 'rig_lqr.yaml', 'rig_fdtsmc12.yaml', 'rig_fdtsmc13.yaml'} <= set(SHIPPED)
    assert {'cartpole_sim.yaml', 'tora_sim.yaml'} <= set(SHIPPED)


@pytest.mark.parametrize('name', SHIPPED)
def test_every_shipped_section_reaches_its_node_in_the_root_and_under_a_namespace(name) -> None:
    """``ros2 launch ... namespace:=r1`` with a shipped file: every node finds its block.

    rcl matches a plain key only against the root-namespace node: the shipped files key
    each block ``/**/NODE`` (the node in any namespace). The same values in /, /r1 and
    /rig/r2, and the recorder's topics relative (resolved in its own namespace).
    """
    path = ROOT / 'config' / name
    data = yaml.safe_load(path.read_text())
    nodes = [s.key for s in files.split(data)]
    assert nodes and all(k.startswith('/**/') for k in nodes), nodes
    for key in nodes:
        node = key.removeprefix('/**/')
        root = files.node_params(path, '/' + node)
        assert root.own and root.values
        for ns in ('/r1', '/rig/r2'):
            assert files.node_params(path, f'{ns}/{node}').values == root.values, (ns, node)
    topics = files.node_params(path, '/r1/mcap_recorder').values['topics']
    assert not [t for t in topics if t.startswith('/')], topics
    # resolved as the recorder resolves them: the root's bag channels as they always were
    from fdtsmc_ros.model.names import absolute

    loop = ['/joint_states', '/effort_controller/commands', '/fdtsmc_controller/status']
    assert [absolute(t) for t in topics][:4] == [*loop, '/diagnostics']
    assert [absolute(t, '/r1') for t in topics][:3] == ['/r1' + t for t in loop]


def test_the_shipped_rig_file_loads_in_the_rig_launch_under_r1() -> None:
    """``rig.launch.xml namespace:=r1`` with config/rig.yaml: all three nodes configured."""
    _loads_in_the_rig_launch(ROOT / 'config' / 'rig.yaml', '/r1')
    _loads_in_the_rig_launch(ROOT / 'config' / 'rig.yaml')


def test_a_plain_keyed_file_reaches_only_the_root_nodes(tmp_path) -> None:
    """Why the shipped files are not plain: rcl's plain key is the root-namespace node only."""
    plain = tmp_path / 'plain.yaml'
    data = yaml.safe_load((ROOT / 'config' / 'rig.yaml').read_text())
    plain.write_text(yaml.safe_dump({k.removeprefix('/**/'): v for k, v in data.items()}))
    _loads_in_the_rig_launch(plain)
    with pytest.raises(files.ParamsFileError, match='no section for node /r1/'):
        _loads_in_the_rig_launch(plain, '/r1')


def test_the_params_file_rig_check_writes_loads_in_every_rig_launch_node(tmp_path) -> None:
    """``rig.launch.xml params:=FILE`` with the file ``fdtsmc rig check`` wrote (drill, 0.6)."""
    from fdtsmc_ros.cli import rig

    out = tmp_path / 'rig_checked.yaml'
    assert rig.main(['check', '--drill', '--firmware', '0.6', '--out', str(out)]) == 0
    _loads_in_the_rig_launch(out)
    _loads_in_the_rig_launch(out, '/r1')  # the shipped /**/ keys kept
    written = files.section(out, 'can_bridge')
    assert written['protocol'] == '0.6' and written['track_limit'] < 0.38
    assert '/**/can_bridge' in yaml.safe_load(out.read_text())


def test_the_params_file_tune_writes_loads_in_every_rig_launch_node(tmp_path) -> None:
    """``fdtsmc tune --params config/rig.yaml`` writes every section, the controller's changed."""
    from fdtsmc_ros.studies.tune_family import write_params

    base = ROOT / 'config' / 'rig.yaml'
    out = tmp_path / 'tuned.yaml'
    ctl = files.section(base, 'fdtsmc_controller')
    tuned = {'track_limit': round(ctl['track_limit'] - 0.01, 4)}
    write_params(out, tuned, 'tuned in a test', base_path=base)
    _loads_in_the_rig_launch(out)
    _loads_in_the_rig_launch(out, '/r1')
    doc, src = yaml.safe_load(out.read_text()), yaml.safe_load(base.read_text())
    assert list(doc) == list(src)  # the same blocks, keyed as the base (/**/NODE)
    assert doc['/**/fdtsmc_controller']['ros__parameters'] == {**ctl, **tuned}
    assert {k: v for k, v in doc.items() if k != '/**/fdtsmc_controller'} == {
        k: v for k, v in src.items() if k != '/**/fdtsmc_controller'
    }


def test_tune_keeps_a_plain_file_plain_and_writes_a_new_one_with_wildcards(tmp_path) -> None:
    """A user's plain file stays plain (their launch has no namespace); from nothing: /**/."""
    from fdtsmc_ros.studies.tune_family import complete_params

    plain = tmp_path / 'plain.yaml'
    plain.write_text(
        'can_bridge:\n  ros__parameters: {channel: can1}\n'
        'fdtsmc_controller:\n  ros__parameters: {law: LQR, u_max: 9.0}\n'
    )
    doc = complete_params({'u_max': 8.0}, plain)
    assert doc == {
        'can_bridge': {'ros__parameters': {'channel': 'can1'}},
        'fdtsmc_controller': {'ros__parameters': {'law': 'LQR', 'u_max': 8.0}},
    }
    assert complete_params({'u_max': 8.0}) == {
        '/**/fdtsmc_controller': {'ros__parameters': {'u_max': 8.0}}
    }
    bridge_only = tmp_path / 'bridge.yaml'
    bridge_only.write_text('/r1/can_bridge:\n  ros__parameters: {channel: can1}\n')
    assert list(complete_params({'u_max': 8.0}, bridge_only)) == [
        '/r1/fdtsmc_controller',
        '/r1/can_bridge',
    ]
