"""``python -m <module>`` for a tool that is also an ``fdtsmc`` subcommand.

Each tool module gives ``add_arguments(parser)`` and ``run(args)``; ``cli.main`` registers
them as a subcommand, and the module's own ``main`` runs the same two standalone through
``standalone``: one parser shape (prog ``python -m <module>``, the description the
docstring's first line) instead of a copy in every module.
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
) -> int:
    """Parse ``argv`` with the module's options and run it; the exit status."""
    first = (doc or '').strip().splitlines()
    parser = argparse.ArgumentParser(
        prog=f'python -m {module}', description=first[0] if first else None
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))
