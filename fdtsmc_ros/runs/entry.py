"""``python -m <module>`` for a tool that is also an ``fdtsmc`` subcommand.

Each tool module gives ``add_arguments(parser)`` and ``run(args)``; ``cli.main`` registers
them as a subcommand, and the module's own ``main`` runs the same two standalone through
``standalone``: one parser shape (prog ``python -m <module>``, or the ``fdtsmc`` command a
cli module names itself by; the description the docstring's first line) instead of a copy
in every module.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence


def standalone(
    module: str,
    doc: str | None,
    add_arguments: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
    argv: Sequence[str] | None = None,
    *,
    prog: str | None = None,
) -> int:
    """Parse ``argv`` with the module's options and run it; the exit status.

    ``prog``: the name usage and errors give (default ``python -m <module>``).
    """
    first = (doc or '').strip().splitlines()
    parser = argparse.ArgumentParser(
        prog=prog or f'python -m {module}', description=first[0] if first else None
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))
