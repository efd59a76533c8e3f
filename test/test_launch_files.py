"""Launch descriptions (for colcon installs) agree with the console scripts and config files.

``launch`` is not installable from PyPI, so the XML is parsed and checked here instead.
"""

from __future__ import annotations

from pathlib import Path
import re
import xml.etree.ElementTree as ET

import pytest
import yaml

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
        assert node.get('name') == NODE_NAMES[exe]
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
            data = yaml.safe_load(cfg.read_text())
            assert node.get('name') in data, f'{cfg.name} has no section for {node.get("name")}'
            assert 'ros__parameters' in data[node.get('name')]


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
    names = {e.get('name') for e in root.iter() if e.tag in ('node', 'lifecycle_node')}
    assert names == {'can_bridge', 'fdtsmc_controller', 'mcap_recorder'}
    return sorted(names)


def _loads_in_the_rig_launch(path: Path) -> None:
    """Every node of rig.launch.xml finds its own section in ``path``.

    The controller's and the bridge's names are ones they know, their values ones their
    rules accept (as the nodes check them at start).
    """
    from fdtsmc_ros.can.bridge_config import BRIDGE_PARAM_NAMES, bridge_config
    from fdtsmc_ros.control.config import PARAM_NAMES, controller_config
    from fdtsmc_ros.params.files import node_params

    for name in _rig_launch_nodes():
        got = node_params(path, name)  # raises, naming the file, when no section matches
        assert got.own, f'{path.name}: {name} has an empty section'
    ctl = node_params(path, 'fdtsmc_controller')
    ctl.check_known(PARAM_NAMES)
    controller_config(ctl.values)
    bridge = node_params(path, 'can_bridge')
    bridge.check_known(BRIDGE_PARAM_NAMES)
    bridge_config({**bridge.values, 'interface': 'virtual'})


def test_the_params_file_rig_check_writes_loads_in_every_rig_launch_node(tmp_path) -> None:
    """``rig.launch.xml params:=FILE`` with the file ``fdtsmc rig check`` wrote (drill, 0.6)."""
    from fdtsmc_ros.cli import rig

    out = tmp_path / 'rig_checked.yaml'
    assert rig.main(['check', '--drill', '--firmware', '0.6', '--out', str(out)]) == 0
    _loads_in_the_rig_launch(out)
    written = yaml.safe_load(out.read_text())['can_bridge']['ros__parameters']
    assert written['protocol'] == '0.6' and written['track_limit'] < 0.38


def test_the_params_file_tune_writes_loads_in_every_rig_launch_node(tmp_path) -> None:
    """``fdtsmc tune --params config/rig.yaml`` writes every section, the controller's changed."""
    from fdtsmc_ros.studies.tune_family import write_params

    base = ROOT / 'config' / 'rig.yaml'
    out = tmp_path / 'tuned.yaml'
    ctl = yaml.safe_load(base.read_text())['fdtsmc_controller']['ros__parameters']
    tuned = {'track_limit': round(ctl['track_limit'] - 0.01, 4)}
    write_params(out, tuned, 'tuned in a test', base_path=base)
    _loads_in_the_rig_launch(out)
    doc, src = yaml.safe_load(out.read_text()), yaml.safe_load(base.read_text())
    assert set(doc) == set(src)
    assert doc['fdtsmc_controller']['ros__parameters'] == {**ctl, **tuned}
    for name in set(src) - {'fdtsmc_controller'}:
        assert doc[name] == src[name], name
