"""``fdtsmc bag``: info, play, replay-controller, plot, animate and recover for recorded bags.

Every command takes a bag directory or a bare ``.mcap`` file. Bad input never ends in a
traceback: one ``error:`` line on stderr and exit code 1 for a bag that cannot be read (or
was read only in part: what was readable is still reported), 2 for bad arguments or
parameters. Only ``play`` loads rclpy, and only once the bag has opened.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import functools
import importlib
from pathlib import Path
import sys
from typing import Any

from fdtsmc_ros.bag.errors import BagError
from fdtsmc_ros.bag.scan import Problem

DEFAULT_PARAMS = 'cartpole_sim'


# Bag tools that live in their own modules (each with add_arguments/run), loaded on use.
TOOLS = {
    'foxglove-layout': (
        'fdtsmc_ros.bag.foxglove',
        "write the Foxglove layout for the package's topics",
    ),
    'samples': ('fdtsmc_ros.bag.samples', 'regenerate the sample bags in bags/ (three processes)'),
    'throughput': ('fdtsmc_ros.bag.throughput', "the bag writer's messages per second"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest='bag_command', metavar='BAG_COMMAND', required=True)
    for name, (module, help_text) in TOOLS.items():
        importlib.import_module(module).add_arguments(
            sub.add_parser(name, help=help_text, description=help_text)
        )
    p = sub.add_parser('info', help='topics, types, counts, duration, rates, damage')
    p.add_argument('path', help='bag directory or .mcap file')
    p.add_argument(
        '--no-verify',
        action='store_true',
        help='trust the summary: do not read every chunk to check it',
    )

    p = sub.add_parser('play', help='republish the recorded messages with their timing')
    p.add_argument('path', help='bag directory or .mcap file')
    p.add_argument('--rate', type=float, default=1.0, help='playback rate (2: twice as fast)')
    p.add_argument('--loop', action='store_true', help='start again at the end')
    p.add_argument(
        '--topics', nargs='+', default=[], metavar='TOPIC', help='play only these topics'
    )
    _add_window(p, 'play')
    p.add_argument(
        '--clock',
        type=float,
        nargs='?',
        const=100.0,
        default=0.0,
        metavar='HZ',
        help='publish /clock (rosgraph_msgs/Clock) at HZ (100 if no value) '
        'for nodes with use_sim_time',
    )
    p.add_argument(
        '--delay',
        type=float,
        default=0.0,
        metavar='S',
        help='wait S seconds before the first message',
    )
    p.add_argument(
        '--wait-for-subscribers',
        type=float,
        default=0.0,
        metavar='S',
        help='wait up to S seconds until every played topic has a subscriber',
    )

    p = sub.add_parser(
        'replay-controller', help='re-run the controller offline over the recorded joint states'
    )
    p.add_argument('path', help='bag directory or .mcap file')
    p.add_argument(
        '--params',
        default=None,
        metavar='FILE',
        help='params file with a fdtsmc_controller section (default: the '
        "package's config/cartpole_sim.yaml; bags do not store parameters)",
    )
    p.add_argument('--law', default=None, help='override the law (FDTSMC12, FDTSMC13, ...)')
    p.add_argument(
        '--set',
        action='append',
        default=[],
        metavar='NAME=VALUE',
        help='override one parameter, e.g. --set lambda1=4.0 (repeatable)',
    )
    p.add_argument(
        '--out',
        default=None,
        metavar='DIR',
        help='write replay_<bag>.png (and .csv) here; by default only when the '
        'effort differs, into the current directory',
    )

    p = sub.add_parser('plot', help='states, effort and sliding surfaces over time (PNG)')
    p.add_argument('path', help='bag directory or .mcap file')
    p.add_argument('--out', required=True, metavar='FILE.png', help='image to write')

    p = sub.add_parser('animate', help='draw the cart-pole from a bag (GIF, or MP4 with ffmpeg)')
    p.add_argument('path', help='bag directory or .mcap file')
    p.add_argument('--out', required=True, metavar='FILE.gif|FILE.mp4', help='animation to write')
    p.add_argument(
        '--L',
        type=float,
        default=0.5,
        metavar='M',
        help='pole half-length, m (default 0.5, the sim; 0.175 for the rig)',
    )
    p.add_argument(
        '--track-half-length',
        type=float,
        default=None,
        metavar='M',
        help='track drawn from -M to +M (default: the recorded cart range, at least 0.4)',
    )
    p.add_argument('--fps', type=float, default=20.0, help='frames per second (default 20)')
    p.add_argument(
        '--speed', type=float, default=1.0, help='bag seconds per second of animation (default 1)'
    )
    _add_window(p, 'animate')
    p.add_argument('--no-progress', action='store_true', help='no progress bar on stderr')

    p = sub.add_parser('recover', help='rewrite truncated files and metadata.yaml after a crash')
    p.add_argument('path', help='bag directory or .mcap file')
    p.add_argument(
        '--no-backup',
        action='store_true',
        help='do not keep the damaged original next to the recovered file',
    )


def _add_window(p: argparse.ArgumentParser, verb: str) -> None:
    """--start and --duration: the part of the bag that play and animate read, alike."""
    p.add_argument(
        '--start',
        type=float,
        default=0.0,
        metavar='S',
        help='skip S seconds from the start of the bag',
    )
    p.add_argument(
        '--duration',
        type=float,
        default=0.0,
        metavar='S',
        help=f'{verb} S seconds of bag time (default: to the end)',
    )


def _fail(text: str, code: int = 1) -> int:
    print(f'error: {text}', file=sys.stderr)
    return code


def _damaged(path: str, problems: list[Problem], what: str) -> int:
    """The one-line error for a bag that was read only in part; 0 if it was whole."""
    if not problems:
        return 0
    more = f' (+{len(problems) - 1} more)' if len(problems) > 1 else ''
    return _fail(f'{path} is damaged: {problems[0]}{more}; {what}')


def _guarded(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Turn every failure into one line and an exit code, never a traceback."""

    @functools.wraps(fn)
    def wrapper(args: argparse.Namespace) -> int:
        from fdtsmc_ros.params.rules import ParameterError

        try:
            return fn(args)
        except BagError as exc:
            return _fail(str(exc))
        except ParameterError as exc:
            return _fail(f'bad parameter: {exc}', 2)
        except OSError as exc:
            return _fail(f'{exc.filename or args.path}: {exc.strerror or exc}', 2)
        except Exception as exc:  # noqa: BLE001 - a bug, or input nobody thought of
            return _fail(f'{args.path}: could not process the bag ({type(exc).__name__}: {exc})')

    return wrapper


@_guarded
def cmd_info(args: argparse.Namespace) -> int:
    from fdtsmc_ros.bag.info import describe

    # Unlike `ros2 bag info`, read every chunk: a damaged chunk is invisible in the summary,
    # and the counts printed are those of the messages actually read.
    info = describe(args.path, verify=not args.no_verify)
    print(info.text, end='')
    return _damaged(
        args.path,
        info.problems,
        f'the figures above cover the readable part ({info.readable} messages)',
    )


@_guarded
def cmd_play(args: argparse.Namespace) -> int:
    from fdtsmc_ros.bag.play import PlayOptions, select_topics
    from fdtsmc_ros.bag.reader import BagReader

    options = PlayOptions(
        rate=args.rate,
        loop=args.loop,
        topics=list(args.topics),
        start=args.start,
        duration=args.duration,
        clock_hz=args.clock,
        delay=args.delay,
        wait_for_subscribers=args.wait_for_subscribers,
    )
    try:
        options.check()
    except ValueError as exc:
        return _fail(str(exc), 2)
    with BagReader(args.path) as bag:  # fail here, before rclpy starts
        topics, warnings = select_topics(bag, options)
        if not topics:
            reason = '; '.join(warnings) or (
                f'damaged: {bag.problems[0]}' if bag.problems else 'no messages'
            )
            return _fail(f'{args.path}: nothing to play ({reason})')
    from rclpy.parameter import Parameter

    from fdtsmc_ros.nodes.player_node import play

    overrides = [
        Parameter('path', value=str(args.path)),
        Parameter('rate', value=float(args.rate)),
        Parameter('loop', value=bool(args.loop)),
        Parameter('start', value=float(args.start)),
        Parameter('duration', value=float(args.duration)),
        Parameter('clock', value=float(args.clock)),
        Parameter('delay', value=float(args.delay)),
        Parameter('wait_for_subscribers', value=float(args.wait_for_subscribers)),
    ]
    if args.topics:
        overrides.append(Parameter('topics', value=list(args.topics)))
    code, node = play(overrides, ['fdtsmc-bag-play'])
    if node is not None and node.stats is not None:
        print(node.stats.summary())
        if code == 0 and node.warnings:
            more = f' (+{len(node.warnings) - 1} more)' if len(node.warnings) > 1 else ''
            code = _fail(f'{node.warnings[0]}{more}; played the other topics')
    return code


@_guarded
def cmd_replay(args: argparse.Namespace) -> int:
    from fdtsmc_ros.bag.replay import load_params, make_config, parse_set, plot_replay, replay
    from fdtsmc_ros.params.resources import config_file

    params = Path(args.params) if args.params else config_file(DEFAULT_PARAMS)
    values = load_params(params)
    changed = parse_set(args.set)
    if args.law:
        changed['law'] = args.law
    values.update(changed)
    config = make_config(values)
    print(
        f'params: {params}'
        + (
            ''
            if args.params
            else ' (default: bags store topics, not '
            'parameters; pass --params with the file the run used)'
        )
    )
    if changed:
        print('changed: ' + ', '.join(f'{k}={v!r}' for k, v in changed.items()))
    result = replay(args.path, config)
    print(result.report())
    if args.out is not None or not result.identical:
        out = Path(args.out or '.')
        name = Path(args.path).name.removesuffix('.mcap')
        title = f'{name}: {config.law_name}' + (
            f' with {", ".join(f"{k}={v}" for k, v in changed.items())}' if changed else ''
        )
        png = plot_replay(result, out / f'replay_{name}.png', title)
        csv = out / f'replay_{name}.csv'
        with open(csv, 'w', encoding='utf-8') as handle:
            handle.write('t_s,engaged,u_recorded,u_recomputed,du\n')
            for row in zip(
                result.time_s, result.engaged, result.recorded, result.recomputed, result.diff
            ):
                # repr of a Python float round-trips exactly: the CSV keeps every bit.
                handle.write(
                    f'{row[0]:.6f},{int(row[1])},{float(row[2])!r},'
                    f'{float(row[3])!r},{float(row[4])!r}\n'
                )
        print(f'plot: {png}\ncsv:  {csv}')
    return _damaged(args.path, result.problems, 'the replay covers the readable part')


def _drawn(kind: str, out: object, count: str, path: str, data: Any) -> int:
    """Plot's and animate's closing line: what was drawn from which series, and any damage."""
    source = 'the controller status' if data.source == 'status' else 'the joint states'
    print(f'{kind}: {out} ({count} from {source})')
    return _damaged(path, data.problems, f'the {kind} shows the readable part')


@_guarded
def cmd_plot(args: argparse.Namespace) -> int:
    from fdtsmc_ros.bag.plot import load, plot

    data = load(args.path)
    out = plot(data, Path(args.out), Path(args.path).name)
    return _drawn('plot', out, f'{data.samples} samples', args.path, data)


@_guarded
def cmd_animate(args: argparse.Namespace) -> int:
    from fdtsmc_ros.bag.animate import run as animate

    try:
        frames, data = animate(
            args.path,
            Path(args.out),
            L=args.L,
            track_half_length=args.track_half_length,
            fps=args.fps,
            speed=args.speed,
            start=args.start,
            duration=args.duration,
            show_progress=not args.no_progress,
        )
    except ValueError as exc:
        return _fail(str(exc), 2)
    return _drawn('animation', args.out, f'{len(frames.t)} frames', args.path, data)


@_guarded
def cmd_recover(args: argparse.Namespace) -> int:
    from fdtsmc_ros.bag.recover import recover

    report = recover(args.path, keep_backup=not args.no_backup)
    print(report)
    print(f'{report.messages_kept} messages readable in {args.path}')
    return 0


COMMANDS = {
    'info': cmd_info,
    'play': cmd_play,
    'replay-controller': cmd_replay,
    'plot': cmd_plot,
    'animate': cmd_animate,
    'recover': cmd_recover,
}


def run(args: argparse.Namespace) -> int:
    if args.bag_command in TOOLS:
        return int(importlib.import_module(TOOLS[args.bag_command][0]).run(args) or 0)
    return COMMANDS[args.bag_command](args)
