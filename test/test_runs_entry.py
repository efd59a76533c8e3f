"""runs.entry.standalone: a subcommand module's ``python -m`` entry (prog, description, run)."""

from __future__ import annotations

import argparse

import pytest

from fdtsmc_ros.runs.entry import standalone

pytestmark = pytest.mark.pure


def _add(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--n', type=int, default=1)


def test_runs_with_the_modules_options_and_returns_its_status() -> None:
    seen: list[int] = []

    def run(args: argparse.Namespace) -> int:
        seen.append(args.n)
        return 3

    assert standalone('pkg.tool', 'Do a thing.\n\nMore.', _add, run, ['--n', '7']) == 3
    assert seen == [7]


def test_help_names_the_module_and_the_docstrings_first_line(capsys) -> None:
    with pytest.raises(SystemExit) as done:
        standalone('pkg.tool', 'Do a thing.\n\nMore.', _add, lambda a: 0, ['--help'])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith('usage: python -m pkg.tool [-h] [--n N]')
    assert 'Do a thing.' in out and 'More.' not in out


def test_prog_names_the_command_in_usage_and_errors(capsys) -> None:
    with pytest.raises(SystemExit) as done:
        standalone('pkg.tool', 'Do.', _add, lambda a: 0, ['--n', 'x'], prog='fdtsmc tool')
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith('usage: fdtsmc tool [-h] [--n N]')
    assert 'fdtsmc tool: error: argument --n' in err


def test_a_bad_option_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as done:
        standalone('pkg.tool', None, _add, lambda a: 0, ['--n', 'x'])
    assert done.value.code == 2
    assert "argument --n: invalid int value: 'x'" in capsys.readouterr().err
