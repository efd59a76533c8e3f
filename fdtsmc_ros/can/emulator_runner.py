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
import threading
import time

import can

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.emulator_config import EmulatorConfig
from fdtsmc_ros.can.odrive_firmware import OdriveEmulator


def _recv(emu: OdriveEmulator, timeout: float) -> can.Message | None:
    try:
        return emu.bus.recv(timeout=timeout)
    except can.CanError:
        emu.stats.rejected['bus receive error'] += 1
        return None


def run_realtime(emu: OdriveEmulator, stop_event: threading.Event,
                 faults: Sequence[tuple[str, float]] = (),
                 clock: Callable[[], float] | None = None) -> None:
    """Run ``emu`` against ``clock`` (default CLOCK_MONOTONIC) until ``stop_event`` is set.

    ``faults`` are (name, t) pairs injected t s after the start.
    """
    assert emu.bus is not None
    clock = clock or time.monotonic
    start = clock() - emu.t
    pending = sorted(faults, key=lambda f: f[1])
    dt = emu.config.plant_dt_s
    plant_every = emu._every(emu.config.plant_event_period_s)
    next_plant = 0
    send_many = getattr(emu.bus, 'send_many', None)
    if send_many is not None:      # a loop iteration's replies in one write
        emu.collect_output()
    while not stop_event.is_set():
        wait = (emu.step_index + 1) * dt - (clock() - start)
        msg = _recv(emu, max(0.0, wait))
        wall = clock()
        emu.run_to(wall - start)
        while msg is not None:      # drain what is waiting: one frame a step lags
            emu.handle(msg)
            msg = _recv(emu, 0.0)
        while pending and pending[0][1] <= wall - start:
            emu.inject(pending.pop(0)[0], wall)
        for fault in emu.take_requests():
            emu.inject(fault, wall)
        if send_many is not None:
            emu.flush_output(send_many)
        if emu.on_event is not None:
            emu.watch_states(wall)
            if plant_every and emu.step_index >= next_plant:
                next_plant = emu.step_index + plant_every
                x = emu.physics.x
                emu.on_event({'event': 'plant', 't': wall, 'pole': float(x[0]),
                              'cart': float(x[2]), 'torque': emu.cart.torque,
                              'force_tv': emu.force_tv, 'state': p.state_name(emu.cart.state)})


def run(bus: can.BusABC, stop_event: threading.Event, config: EmulatorConfig | None = None,
        faults: Sequence[tuple[str, float]] = (),
        on_event: Callable[[dict], None] | None = None,
        control: Callable[[OdriveEmulator], None] | None = None) -> OdriveEmulator:
    """Run an emulator in real time on ``bus`` until ``stop_event`` is set; returns it.

    ``control(emu)``, if given, is started in a daemon thread (for example a stdin reader
    calling ``emu.request``).
    """
    emu = OdriveEmulator(bus, config)
    emu.on_event = on_event
    if control is not None:
        threading.Thread(target=control, args=(emu,), daemon=True).start()
    run_realtime(emu, stop_event, faults)
    return emu
