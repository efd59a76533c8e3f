"""The Foxglove layout for a cart-pole bag (``config/foxglove_layout.json``), built from code.

One 3D panel shows the markers (``nodes.markers``) in their fixed frame; plots beside it
show the pole angle and cart position (the controller's view from its status topic and the
sensor's from the joint states), the effort (commanded and as the controller computed it)
and the sliding surfaces. Topic names, joint order and status fields come from the
package's one place for each (``model.names``, ``model.joints``), so the layout cannot drift
from what the nodes publish; a test checks the committed JSON against :func:`layout`.
Regenerate with ``python -m fdtsmc_ros.bag.foxglove``. No rclpy import.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any

from fdtsmc_ros.model.joints import CART_JOINT, POLE_JOINT, PUBLISHED_JOINTS, STATUS_INDEX
from fdtsmc_ros.model.names import (
    EFFORT_TOPIC,
    JOINT_STATES_TOPIC,
    MARKER_FRAME,
    MARKERS_TOPIC,
    STATUS_TOPIC,
    absolute,
)
from fdtsmc_ros.runs.entry import standalone

LAYOUT_FILE = Path(__file__).resolve().parents[1] / 'config' / 'foxglove_layout.json'


def status(field: str) -> str:
    """Message path of one status field (its column, ``STATUS_INDEX``)."""
    return f'{absolute(STATUS_TOPIC)}.data[{STATUS_INDEX[field]}]'


def joint(name: str) -> str:
    """Message path of one joint's position in the published JointState order."""
    return f'{absolute(JOINT_STATES_TOPIC)}.position[{PUBLISHED_JOINTS["cartpole"].index(name)}]'


def _plot(title: str, series: list[tuple[str, str]]) -> dict[str, Any]:
    return {
        'title': title,
        'paths': [
            {'value': path, 'label': label, 'enabled': True, 'timestampMethod': 'receiveTime'}
            for path, label in series
        ],
        'showXAxisLabels': True,
        'showYAxisLabels': True,
        'showLegend': True,
        'legendDisplay': 'floating',
        'isSynced': True,
        'xAxisVal': 'timestamp',
    }


def layout() -> dict[str, Any]:
    """The layout mapping Foxglove imports (Layouts -> Import from file)."""
    scene = {
        'foxglovePanelTitle': 'cart-pole',
        'cameraState': {
            'perspective': False,
            'distance': 3.0,
            'phi': 90.0,
            'thetaOffset': 0.0,
            'target': [0.0, 0.0, 0.4],
            'targetOffset': [0.0, 0.0, 0.0],
            'targetOrientation': [0, 0, 0, 1],
            'fovy': 45.0,
            'near': 0.01,
            'far': 100.0,
        },
        'followMode': 'follow-none',
        'followTf': MARKER_FRAME,
        'scene': {'enableStats': False},
        'transforms': {},
        'topics': {absolute(MARKERS_TOPIC): {'visible': True}},
        'layers': {
            'grid': {
                'layerId': 'foxglove.Grid',
                'instanceId': 'grid',
                'label': 'Grid',
                'visible': True,
                'frameLocked': True,
                'size': 2,
                'divisions': 20,
                'lineWidth': 1,
                'color': '#248eff',
                'position': [0, 0, 0],
                'rotation': [0, 0, 0],
            }
        },
    }
    panels = {
        '3D!cartpole': scene,
        'Plot!pole': _plot(
            'pole angle x1 (rad)', [(status('x1'), 'controller x1'), (joint(POLE_JOINT), 'sensor')]
        ),
        'Plot!cart': _plot(
            'cart position x3 (m)', [(status('x3'), 'controller x3'), (joint(CART_JOINT), 'sensor')]
        ),
        'Plot!effort': _plot(
            'effort (N)',
            [(f'{absolute(EFFORT_TOPIC)}.data[0]', 'commanded'), (status('u'), 'controller u')],
        ),
        'Plot!surfaces': _plot(
            'sliding surfaces', [(status('sigma1'), 'sigma1'), (status('sigma2'), 'sigma2')]
        ),
    }
    tree = {
        'direction': 'row',
        'first': '3D!cartpole',
        'second': {
            'direction': 'column',
            'first': {'direction': 'column', 'first': 'Plot!pole', 'second': 'Plot!cart'},
            'second': {'direction': 'column', 'first': 'Plot!effort', 'second': 'Plot!surfaces'},
        },
        'splitPercentage': 45,
    }
    return {
        'configById': panels,
        'globalVariables': {},
        'userNodes': {},
        'linkedGlobalVariables': [],
        'playbackConfig': {'speed': 1.0, 'messageOrder': 'receiveTime'},
        'layout': tree,
    }


def dumps() -> str:
    return json.dumps(layout(), indent=2) + '\n'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc bag foxglove-layout`` and ``python -m`` share them)."""
    parser.add_argument(
        'out',
        nargs='?',
        type=Path,
        default=LAYOUT_FILE,
        help='where to write the layout (default: the shipped config/ copy)',
    )


def run(args: argparse.Namespace) -> int:
    out = args.out
    out.write_text(dumps(), encoding='utf-8')
    print(f'wrote {out}')
    return 0


def main(argv: list[str] | None = None) -> int:
    return standalone('fdtsmc_ros.bag.foxglove', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
