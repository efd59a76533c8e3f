"""params.files.section / block: one node's values however a file keys them.

And writers that keep the file's key style (plain stays plain, ``/**/`` stays ``/**/``;
new: ``/**/``).
"""

from __future__ import annotations

import pickle

import pytest
import yaml

from fdtsmc_ros.params import files

pytestmark = pytest.mark.pure


def _doc(text: str) -> dict:
    return yaml.safe_load(text)


@pytest.mark.parametrize(
    'text',
    [
        'ctl:\n  ros__parameters: {a: 1}\n',
        '/ctl:\n  ros__parameters: {a: 1}\n',
        '/**/ctl:\n  ros__parameters: {a: 1}\n',
        '/**:\n  ros__parameters: {a: 1}\n',
        '/*:\n  ros__parameters: {a: 1}\n',
    ],
    ids=['plain', 'slash', 'any-ns', 'all', 'one-token'],
)
def test_every_key_style_gives_a_root_node_its_values(text) -> None:
    assert files.section(_doc(text), 'ctl') == {'a': 1}
    assert files.section(_doc(text), '/ctl') == {'a': 1}


def test_plain_keys_miss_a_namespaced_node_and_wildcards_reach_it() -> None:
    """rcl: a plain key is the root node only; ``/**/ctl`` is ctl in any namespace."""
    plain = _doc('ctl:\n  ros__parameters: {a: 1}\n')
    with pytest.raises(
        files.ParamsFileError,
        match=r"no section for node /r1/ctl.*'ctl' is node /ctl only; key it '/\*\*/ctl'",
    ):
        files.section(plain, '/r1/ctl')
    assert files.section(plain, '/r1/ctl', required=False) == {}
    wild = _doc('/**/ctl:\n  ros__parameters: {a: 1}\n')
    assert files.section(wild, '/r1/ctl') == files.section(wild, '/a/b/ctl') == {'a': 1}
    assert files.section(wild, '/r1/other', required=False) == {}


def test_a_namespaced_key_is_that_namespace_only_and_a_bare_name_finds_it() -> None:
    doc = _doc('/r1/ctl:\n  ros__parameters: {a: 1}\n')
    assert files.section(doc, '/r1/ctl') == {'a': 1}
    assert files.section(doc, '/r2/ctl', required=False) == {}
    assert files.section(doc, '/ctl', required=False) == {}
    # a tool asking for 'ctl' means the one rig the file configures
    assert files.section(doc, 'ctl') == {'a': 1}
    nested = _doc('r1:\n  ctl:\n    ros__parameters: {a: {b: 2}}\n')
    assert files.section(nested, 'ctl') == {'a.b': 2}  # nested keys: namespace, dotted names


def test_a_bare_name_in_several_namespaces_is_refused_naming_them() -> None:
    doc = _doc('/r1/ctl:\n  ros__parameters: {a: 1}\n/r2/ctl:\n  ros__parameters: {a: 2}\n')
    with pytest.raises(files.ParamsFileError, match=r'several namespaces \(/r1, /r2\).*/r1/ctl'):
        files.section(doc, 'ctl')
    assert files.section(doc, '/r2/ctl') == {'a': 2}


def test_blocks_merge_in_file_order_later_winning() -> None:
    """As rcl: every matching block applies, a later one overriding an earlier one."""
    doc = _doc(
        '/**:\n  ros__parameters: {a: 0, b: 0, c: 0}\n'
        'ctl:\n  ros__parameters: {a: 1, b: 1}\n'
        '/**/ctl:\n  ros__parameters: {b: 2}\n'
        '/other:\n  ros__parameters: {c: 9}\n'
    )
    assert files.section(doc, 'ctl') == {'a': 1, 'b': 2, 'c': 0}
    assert files.section(doc, '/r1/ctl') == {'a': 0, 'b': 2, 'c': 0}  # plain 'ctl' is root's
    later_all = _doc('ctl:\n  ros__parameters: {a: 1}\n/**:\n  ros__parameters: {a: 0}\n')
    assert files.section(later_all, 'ctl') == {'a': 0}


def test_section_reads_paths_and_names_the_file(tmp_path) -> None:
    path = tmp_path / 'p.yaml'
    path.write_text('/**/ctl:\n  ros__parameters: {a: 1}\n')
    assert files.section(path, '/r1/ctl') == {'a': 1}
    with pytest.raises(files.ParamsFileError, match=f'{path}.*no section for node /sim'):
        files.section(path, 'sim')
    err = files.ParamsFileError('a message', path)
    again = pickle.loads(pickle.dumps(err))  # from a worker process, as itself
    assert type(again) is files.ParamsFileError and str(again) == 'a message'


@pytest.mark.parametrize(
    'text,prefix',
    [
        ('ctl:\n  ros__parameters: {}\nsim:\n  ros__parameters: {}\n', ''),
        ('/**/ctl:\n  ros__parameters: {}\n/**:\n  ros__parameters: {}\n', '/**/'),
        ('/r1/ctl:\n  ros__parameters: {}\n', '/r1/'),
        ('ctl:\n  ros__parameters: {}\n/**/sim:\n  ros__parameters: {}\n', '/**/'),  # mixed
        ('/**:\n  ros__parameters: {}\n', '/**/'),
        ('{}', '/**/'),
    ],
)
def test_key_prefix_is_the_files_style_and_wildcards_otherwise(text, prefix) -> None:
    assert files.key_prefix(_doc(text)) == prefix


def test_block_writes_into_the_existing_block_or_adds_one_in_the_files_style() -> None:
    plain = _doc('ctl:\n  ros__parameters: {a: 1}\n/**:\n  ros__parameters: {z: 0}\n')
    files.block(plain, 'ctl')['a'] = 2
    files.block(plain, 'sim')['b'] = 3
    assert plain == {
        'ctl': {'ros__parameters': {'a': 2}},
        '/**': {'ros__parameters': {'z': 0}},
        'sim': {'ros__parameters': {'b': 3}},
    }
    wild = _doc('/**/ctl:\n  ros__parameters:\n')  # an empty block in the file
    files.block(wild, 'ctl')['a'] = 1
    files.block(wild, 'sim')['b'] = 2
    assert wild == {
        '/**/ctl': {'ros__parameters': {'a': 1}},
        '/**/sim': {'ros__parameters': {'b': 2}},
    }
    assert files.document({'ctl': {'a': 1}, 'sim': {}}) == {
        '/**/ctl': {'ros__parameters': {'a': 1}},
        '/**/sim': {'ros__parameters': {}},
    }
    with pytest.raises(files.ParamsFileError, match="nested .*'r1/ctl:'"):
        files.block(_doc('r1:\n  ctl:\n    ros__parameters: {a: 1}\n'), 'ctl')


def test_a_written_document_reads_back_the_same_for_every_namespace(tmp_path) -> None:
    """Round trip: document -> YAML file -> rcl's lookup, in the root and under /r1."""
    path = tmp_path / 'new.yaml'
    path.write_text(yaml.safe_dump(files.document({'ctl': {'a': 1.5, 'l': [1, 2]}})))
    assert path.read_text().startswith('/**/ctl:')
    for fqn in ('/ctl', '/r1/ctl'):
        assert files.node_params(path, fqn).values == {'a': 1.5, 'l': [1, 2]}
