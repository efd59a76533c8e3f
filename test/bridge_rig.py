"""BridgeCore against the in-memory emulated drive, in simulated time: one rig for the pure tests.

Every period the rig hands the core's frames to the emulator and the emulator's replies back
to the core, so watchdog reaction times are exact multiples of the period and the numbers the
tests assert do not depend on the machine's load (test_can_bridge_core,
test_safety_branches_core).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import can

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.bridge import BridgeCore, JointSample
from fdtsmc_ros.can.bridge_config import bridge_config
from fdtsmc_ros.emulator.emulator import EmulatorConfig, OdriveEmulator


class BridgeRig:
    """BridgeCore <-> OdriveEmulator frame exchange at the bridge rate, in simulated time.

    ``firmware`` is the emulated drive's generation (the class attribute when None, so a
    module can run all its tests once per generation) and the bridge's ``protocol`` unless
    the params name one, as configure would settle it. ``angle``: the pole's start angle off
    upright (rad); None keeps the emulator's own start pose. ``drop`` filters the drive's
    replies the core sees (a lost SDO answer, a silent node). ``to_drive`` keeps every frame
    sent to the drive, ``samples`` every joint sample, ``idle_at`` when the cart's axis first
    went from closed loop to IDLE.
    """

    firmware = '0.5'

    def __init__(
        self,
        firmware: str | None = None,
        angle: float | None = 0.05,
        emu: dict | None = None,
        **params,
    ) -> None:
        fw = self.firmware if firmware is None else firmware
        self.core = BridgeCore(bridge_config({'interface': 'virtual', 'protocol': fw, **params}))
        cfg = replace(EmulatorConfig(), firmware=fw, **(emu or {}))
        if angle is not None:
            cfg = replace(cfg, initial_state=(angle, 0.0, 0.0, 0.0))
        self.emu = OdriveEmulator(None, cfg, log_sent=True)
        self.t = 0.0
        self.drop: Callable[[can.Message], bool] = lambda msg: False
        self.to_drive: list[can.Message] = []
        self.samples: list[JointSample] = []
        self.idle_at: float | None = None
        self._was_closed = False

    def send(self, frames) -> None:
        self.to_drive += frames
        for f in frames:
            self.emu.handle(f)

    def step(self, effort: float | None = None) -> None:
        """One period: the effort (if any) and the tick, then the drive's replies to the core."""
        self.t += self.core.config.period
        frames = [] if effort is None else self.core.on_effort(effort, self.t)[1]
        self.send(frames + self.core.tick(self.t))
        self.emu.run_to(self.t)
        sent, self.emu.sent[:] = list(self.emu.sent), []
        for _, msg in sent:
            if self.drop(msg):
                continue
            out, sample = self.core.on_frame(msg, self.t)
            self.send(out)
            if sample is not None:
                self.samples.append(sample)
        closed = self.emu.cart.state == p.AxisState.CLOSED_LOOP_CONTROL
        if self.idle_at is None and self.emu.cart.state == p.AxisState.IDLE and self._was_closed:
            self.idle_at = self.t
        self._was_closed = closed

    def run(self, seconds: float, effort: float | None = None) -> None:
        for _ in range(round(seconds / self.core.config.period)):
            self.step(effort)

    def configure(self) -> str | None:
        """What configure does: probe, wait for heartbeats, detect, then the 0.6 reads."""
        self.send(self.core.version_polls())
        self.run(0.3)
        proto = self.core.detect()
        self.send(self.core.configure_frames())
        self.run(0.02)
        self.core.check_drive()
        return proto

    def arm(self, effort: float = 0.0) -> None:
        """Commands flowing, then an arm request, until the drive is armed (asserted)."""
        self.run(0.2, effort)
        frames, refusal = self.core.request_arm(self.t)
        assert refusal is None, refusal
        self.send(frames)
        self.run(0.15, effort)
        assert self.core.arming.armed, self.core.refusal
