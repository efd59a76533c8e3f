"""An excitation run on the emulated ODrive over the CAN hub: the rig path with a known rig.

``excite_on_emulator(case, duration, workdir)`` starts ``fdtsmc_ros.emulator.pty_hub`` (two
ports), the emulated drive (``fdtsmc_ros.emulator.emulator``) with the family case's plant,
actuator and encoder zeros behind it (its rig flags), and ``fdtsmc excite --rig`` with
``config/rig.yaml`` over the hub, as ``fdtsmc hil`` and test_excite run them (hub and drive
SCHED_FIFO where permitted). It needs ROS 2 discovery confined (scripts/netns). Returns the
bag, the true values identification should find, and the excite run's output.

What the delay's truth is here: the drive's transport delay and lag, plus one plant step
(``plant_dt_s``: a torque frame acts from the drive's next step, on average half a step
later; a count reply reports the last step, on average half a step old). The CAN and hub
transport both ways (a few tenths of a ms) is not added: it is part of the effective delay
identify finds, and shows as its error.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import sys
import time

from fdtsmc_ros.emulator.emulator import RIG_FLAGS, process_command
from fdtsmc_ros.emulator.emulator_config import EmulatorConfig, for_case
from fdtsmc_ros.model.family import RigCase


@dataclass
class EmulatedRun:
    bag: Path
    truth: dict[str, float]
    returncode: int
    stdout: str
    stderr: str
    rearmed: int  # timing faults the run re-armed after


def case_flags(case: RigCase) -> list[str]:
    """The emulator's rig flags (can.emulator.RIG_FLAGS) that put ``case`` behind the drive."""
    cfg = for_case(case, 'draw')
    out: list[str] = []
    for flag, name, _ in RIG_FLAGS:
        out += [flag, repr(getattr(cfg, name))]
    return out


def case_truth(case: RigCase) -> dict[str, float]:
    """What identify should find on the emulated drive (see the module's note on delay)."""
    from fdtsmc_ros.ident.report import case_truth as truth

    return truth(case, EmulatorConfig.plant_dt_s)


class EmulatedDrive:
    """pty hub (two ports) + the emulated ODrive on its second port, pole held until armed.

    ``paths[0]`` is the port for the bridge; ``control`` lets the caller write faults to the
    drive's stdin (``emu.proc.stdin``). Hub and drive run SCHED_FIFO where permitted, as
    ``fdtsmc hil`` runs them. ``stop()`` ends both.
    """

    def __init__(
        self, workdir: Path, flags: list[str], env: dict | None = None, control: bool = False
    ) -> None:
        from fdtsmc_ros.runs.procs import raise_priority, start, start_pty_hub

        self.hub, self.paths = start_pty_hub(workdir, 2, env=env)
        self.emu = None
        try:
            self.emu = start(
                'emulator',
                process_command(
                    self.paths[1],
                    '--rig',
                    'realistic',
                    '--hold-until-armed',
                    *flags,
                    *(['--control'] if control else []),
                    interface='slcan-fast',
                ),
                workdir,
                env=env,
                stdin=control,
                preexec=raise_priority,
            )
            time.sleep(1.0)
        except BaseException:
            self.stop()
            raise

    def excite_args(
        self,
        workdir: Path,
        duration: float,
        rearm: int,
        params: str = 'config/rig.yaml',
        short: bool = False,
    ) -> list[str]:
        """``fdtsmc excite --rig`` arguments for a run against this drive.

        ``short``: a duration under the identification minimum is allowed (a test of the
        path, not of identification).
        """
        return (['--short'] if short else []) + [
            '--rig',
            '--params',
            params,
            '--duration',
            f'{duration:g}',
            '--bag',
            str(workdir / 'bag'),
            '--can-interface',
            'slcan-fast',
            '--can-channel',
            self.paths[0],
            '--out',
            str(workdir),
            '--rearm',
            str(rearm),
        ]

    def stop(self) -> None:
        try:
            if self.emu is not None:
                self.emu.stop()
        finally:
            self.hub.stop()


def excite_on_emulator(
    case: RigCase,
    duration: float,
    workdir: Path,
    rearm: int = 20,
    params: str = 'config/rig.yaml',
    seed: int = 0,
    timeout: float | None = None,
    short: bool = False,
) -> EmulatedRun:
    """Run ``fdtsmc excite --rig`` against the emulated drive with ``case`` behind it.

    ``short``: a duration under the identification minimum (``excite --short``).
    """
    import subprocess

    workdir.mkdir(parents=True, exist_ok=True)
    drive = EmulatedDrive(workdir, case_flags(case))
    try:
        r = subprocess.run(
            [
                sys.executable,
                '-m',
                'fdtsmc_ros.cli.excite',
                *drive.excite_args(workdir, duration, rearm, params, short),
                '--seed',
                str(seed),
            ],
            capture_output=True,
            text=True,
            timeout=timeout or duration + 120.0,
        )
    finally:
        drive.stop()
    rearmed = r.stdout.count('re-arming (')
    return EmulatedRun(workdir / 'bag', case_truth(case), r.returncode, r.stdout, r.stderr, rearmed)
