"""Bridge-shaped load over the pty hub, to see whether a host loop at R Hz keeps up.

Three processes, as `fdtsmc hil` will have them: `pty_hub`, the emulator, and this host,
which every period sends one Set_Input_Torque(0) and two Get_Encoder_Count RTR polls and
matches each count reply to its poll (FIFO per axis) for the reply latency.

    python -m fdtsmc_ros.bench.loop_bench --rate 1000 --interface slcan-fast
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

from fdtsmc_ros.can import protocol as p
from fdtsmc_ros.can.buses import open_bus
from fdtsmc_ros.runs.entry import standalone


def loop_bench(rate_hz: float, interface: str = 'slcan', duration_s: float = 3.0) -> dict:
    """Run the load; returns replies received/expected, latency stats and lateness."""
    from fdtsmc_ros.emulator.emulator import process_command
    from fdtsmc_ros.runs.procs import start_pty_hub

    logs = Path(tempfile.mkdtemp(prefix='fdtsmc-loop-bench-'))
    hub, paths = start_pty_hub(logs, 2, preexec=None)
    emu = subprocess.Popen(
        process_command(paths[1], '--duration', str(duration_s + 5), interface=interface),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        emu.stdout.readline()
        host = open_bus(interface, paths[0])
        time.sleep(0.3)
        periods = int(duration_s * rate_hz)
        pending: dict[int, list[float]] = {0: [], 1: []}
        latencies: list[float] = []
        t0 = time.perf_counter()
        due, k = t0, 0
        while k < periods:
            now = time.perf_counter()
            if now >= due:
                host.send(p.set_input_torque(0, 0.0))
                for node in (0, 1):
                    host.send(p.poll(p.Cmd.GET_ENCODER_COUNT, node))
                    pending[node].append(now)
                due += 1.0 / rate_hz
                k += 1
            while (msg := host.recv(0.0)) is not None:
                rec = p.decode(msg)
                if isinstance(rec, p.EncoderCount):
                    latencies.append(time.perf_counter() - pending[rec.node_id].pop(0))
        elapsed = time.perf_counter() - t0
        host.shutdown()
    finally:
        emu.terminate()
        emu.wait(5)
        hub.stop()
    latencies.sort()
    return {
        'rate_hz': rate_hz,
        'interface': interface,
        'replies': len(latencies),
        'expected': 2 * periods,
        'late_s': elapsed - duration_s,
        'latency_median_ms': 1e3 * statistics.median(latencies),
        'latency_p99_ms': 1e3 * latencies[int(0.99 * (len(latencies) - 1))],
        'latency_max_ms': 1e3 * latencies[-1],
    }


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """This command's options (``fdtsmc`` and ``python -m`` share them)."""
    ap.add_argument('--rate', type=float, default=1000.0, help='host loop rate, Hz')
    ap.add_argument('--interface', default='slcan', choices=('slcan', 'slcan-fast'))
    ap.add_argument('--duration', type=float, default=3.0)


def run(args: argparse.Namespace) -> int:
    for key, value in loop_bench(args.rate, args.interface, args.duration).items():
        print(f'{key}: {value:.3f}' if isinstance(value, float) else f'{key}: {value}')
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return standalone('fdtsmc_ros.bench.loop_bench', __doc__, add_arguments, run, argv)


if __name__ == '__main__':
    sys.exit(main())
