"""The emulated ODrive on the wall clock: block on the bus until the next plant step, repeat.

For measuring reaction times across processes, the runner reports events through
``emu.on_event`` (the CLI's ``--events`` prints them as JSON lines): every change of an
axis's state or error, every injected fault, and with ``plant_event_period_s`` the true
pole angle and cart position, stamped with the run clock (CLOCK_MONOTONIC, which all
processes on the machine share), and ``force_tv``: the commanded cart force's total variation
so far (sum of |change| at every plant step, N).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import threading
import time

import can

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.emulator.emulator_config import EmulatorConfig
from fdtsmc_ros.emulator.odrive_firmware import OdriveEmulator


def _recv(emu: OdriveEmulator, timeout: float) -> can.Message | None:
    try:
        return emu.bus.recv(timeout=timeout)
    except (can.CanError, OSError, ValueError) as exc:  # pyserial's errors are OSErrors
        emu.stats.rejected['bus receive error'] += 1
        emu.last_bus_error = f'{type(exc).__name__}: {exc}'
        return None


def _bus_errors(emu: OdriveEmulator) -> int:
    return emu.stats.send_errors + emu.stats.rejected['bus receive error']


@dataclass
class Pace:
    """How well the runner kept up with the wall clock: its own stalls, for the logs.

    A gap is the time between two loop iterations (normally under a plant step); one over
    ``GAP_S`` means the drive was silent that long (the host, or this process, stalled),
    which a bridge reads as a silent drive.
    """

    GAP_S = 0.02
    iterations: int = 0
    gaps: int = 0  # over GAP_S
    max_gap: float = 0.0
    worst: list[tuple[float, float]] = field(default_factory=list)  # (run t, gap s)

    def note(self, t: float, gap: float) -> None:
        self.iterations += 1
        if gap > self.GAP_S:
            self.gaps += 1
            self.worst = sorted([*self.worst, (t, gap)], key=lambda w: -w[1])[:5]
        self.max_gap = max(self.max_gap, gap)

    def describe(self) -> str:
        worst = ', '.join(f'{g * 1e3:.0f} ms at t={t:.1f} s' for t, g in self.worst)
        return (
            f'{self.iterations} loop iterations, {self.gaps} gaps over '
            f'{self.GAP_S * 1e3:.0f} ms, max {self.max_gap * 1e3:.1f} ms'
            + (f' ({worst})' if worst else '')
        )


def run_realtime(
    emu: OdriveEmulator,
    stop_event: threading.Event,
    faults: Sequence[tuple[str, float]] = (),
    clock: Callable[[], float] | None = None,
    pace: Pace | None = None,
) -> Pace:
    """Run ``emu`` against ``clock`` (default CLOCK_MONOTONIC) until ``stop_event`` is set.

    ``faults`` are (name, t) pairs injected t s after the start. Returns ``pace`` (or a new
    Pace): the loop's gaps. When every receive and send has failed for
    ``config.bus_lost_after_s`` (the hub or adapter is gone), it stops and says why in
    ``emu.bus_lost`` (issue 21: the emulator notices that its bus went away).
    """
    pace = pace if pace is not None else Pace()
    assert emu.bus is not None
    clock = clock or time.monotonic
    start = clock() - emu.t
    pending = sorted(faults, key=lambda f: f[1])
    dt = emu.config.plant_dt_s
    plant_every = emu._every(emu.config.plant_event_period_s)
    next_plant = 0
    send_many = getattr(emu.bus, 'send_many', None)
    if send_many is not None:  # a loop iteration's replies in one write
        emu.collect_output()
    last = clock()
    lost_after = emu.config.bus_lost_after_s
    failing_since: float | None = None
    errors = _bus_errors(emu)
    sent = emu.stats.sent
    while not stop_event.is_set():
        wait = (emu.step_index + 1) * dt - (clock() - start)
        msg = _recv(emu, max(0.0, wait))
        wall = clock()
        now_errors = _bus_errors(emu)
        if now_errors > errors:
            failing_since = wall if failing_since is None else failing_since
            if lost_after > 0 and wall - failing_since >= lost_after:
                emu.bus_lost = (
                    f'bus failed for {wall - failing_since:.1f} s ({now_errors} errors; last: '
                    f'{emu.last_bus_error or "send failed"})'
                )
                emu._event({'event': 'bus-lost', 't': wall, 'reason': emu.bus_lost})
                break
        elif msg is not None or emu.stats.sent > sent:
            # the bus works (a frame in, or one of ours out): a failure before is over. Not
            # only frames in: on a bus where nobody else talks yet, a glitch would be
            # remembered, and one failed read many seconds later read as a long failure.
            failing_since = None
        errors, sent = now_errors, emu.stats.sent
        pace.note(wall - start, wall - last)
        last = wall
        emu.run_to(wall - start)
        # Each state change is stamped just after what made it: the plant's steps up to
        # `wall` (its own watchdog) at `wall`, a frame when it has been handled. Not all at
        # `wall`: a frame drained after it (an Estop read 5 ms into a drain) must not date
        # its change before it came; nor at the iteration's end, which a long drain delays.
        watch = emu.watch_states if emu.on_event is not None else None
        if watch is not None:
            watch(wall)
        while msg is not None:  # drain what is waiting: one frame a step lags
            emu.handle(msg)
            if watch is not None:
                watch(clock())
            msg = _recv(emu, 0.0)
        while pending and pending[0][1] <= wall - start:
            emu.inject(pending.pop(0)[0], wall)
        for fault in emu.take_requests():
            emu.inject(fault, wall)
        emu.take_hand_requests()
        if send_many is not None:
            emu.flush_output(send_many)
        if watch is not None:
            watch(clock())  # the injected faults and the hand's moves
            if plant_every and emu.step_index >= next_plant:
                next_plant = emu.step_index + plant_every
                x = emu.physics.x
                emu.on_event(
                    {
                        'event': 'plant',
                        't': wall,
                        'pole': float(x[0]),
                        'cart': float(x[2]),
                        'torque': emu.cart.torque,
                        'force_tv': emu.force_tv,
                        'state': p.state_name(emu.cart.state),
                    }
                )
    return pace


def run(
    bus: can.BusABC,
    stop_event: threading.Event,
    config: EmulatorConfig | None = None,
    faults: Sequence[tuple[str, float]] = (),
    on_event: Callable[[dict], None] | None = None,
    control: Callable[[OdriveEmulator], None] | None = None,
    pace: Pace | None = None,
) -> OdriveEmulator:
    """Run an emulator in real time on ``bus`` until ``stop_event`` is set; returns it.

    ``control(emu)``, if given, is started in a daemon thread (for example a stdin reader
    calling ``emu.request``); ``pace`` collects the loop's gaps.
    """
    emu = OdriveEmulator(bus, config)
    emu.on_event = on_event
    if control is not None:
        threading.Thread(target=control, args=(emu,), daemon=True).start()
    run_realtime(emu, stop_event, faults, pace=pace)
    return emu
