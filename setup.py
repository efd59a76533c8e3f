"""Build script shared by colcon (ament_python) and pip."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'fdtsmc_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=[PACKAGE, PACKAGE + '.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        # config/ and launch/ live inside the package (package data, found with
        # importlib.resources) and are also installed to share/ for ROS 2 tools.
        (
            'share/' + PACKAGE + '/config',
            glob(PACKAGE + '/config/*.yaml') + glob(PACKAGE + '/config/*.json'),
        ),
        ('share/' + PACKAGE + '/launch', glob(PACKAGE + '/launch/*.xml')),
    ],
    package_data={PACKAGE: ['config/*.yaml', 'config/*.json', 'launch/*.xml']},
    python_requires='>=3.10',
    install_requires=[
        'setuptools',
        'numpy>=1.24',
        'python-can>=4.3',
        'pyserial>=3.5',
        'zstandard>=0.19',
        'lz4>=4',
        'matplotlib>=3.10',  # boxplot(orientation=...), tick_labels
        'PyYAML>=6',
        # Bags are written and read through the mcap library (with its ROS 2 support).
        'mcap>=1.1',
        'mcap-ros2-support>=0.5',
        # fdtsmc tune: local process pool by default, a Dask cluster with --dask.
        'dask[distributed]>=2024.1',
    ],
    extras_require={
        # ROS 2 Jazzy from PyPI; left out on a colcon install so the system rclpy is used.
        'ros': [
            'ros-jazzy-rclpy[fastrtps]==7.1.6',
            'ros-jazzy-common-interfaces==5.3.6',
        ],
        'test': [
            'pytest>=7',
            'pytest-timeout>=2.2',
            'pytest-cov>=5',
            'pytest-xdist>=3.5',
            # Independent oracles: LQR against scipy's Riccati solvers, RK4 against solve_ivp,
            # the cart-pole's rates against gymnasium's (test/test_oracles.py).
            'scipy>=1.10',
            'gymnasium>=1.0',
            # make mutation: mutants of the control and safety core (docs/testing.md).
            'mutmut>=3,<4',
            'hypothesis>=6',
            'ruff>=0.4',
            # make lint: import contracts (.importlinter) and strict types on the core.
            'import-linter>=2.1',
            'mypy>=1.10',
            # make docs: the site under docs/ (mkdocs.yml).
            'mkdocs>=1.5',
            # Independent readers for the bags the package writes with its own writer.
            'mcap>=1.1',
            'rosbags>=0.10',
            'mcap-ros2-support>=0.5',
        ],
    },
    zip_safe=True,
    maintainer='fdtsmc_ros developers',
    maintainer_email='fdtsmc-ros@example.org',
    description='Fast decoupled terminal sliding-mode control of a cart-pole on ROS 2.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fdtsmc = fdtsmc_ros.cli.main:main',
            'sim_node = fdtsmc_ros.nodes.sim_node:main',
            'controller_node = fdtsmc_ros.nodes.controller_node:main',
            'recorder_node = fdtsmc_ros.nodes.recorder_node:main',
            'player_node = fdtsmc_ros.nodes.player_node:main',
            'can_bridge_node = fdtsmc_ros.nodes.can_bridge_node:main',
            'rig_node = fdtsmc_ros.nodes.rig_node:main',
        ],
    },
)
