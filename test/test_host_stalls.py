"""The host stall probe's file and its figure: what conftest and the bench read from it."""

from pathlib import Path

import pytest

from fdtsmc_ros.bench.host_stalls import READY, Stall, is_ready, read_stalls, worst_overrun

pytestmark = pytest.mark.pure


def test_the_file_reads_back_and_a_half_written_line_is_skipped(tmp_path: Path) -> None:
    out = tmp_path / 'stalls.txt'
    assert not is_ready(out) and read_stalls(out) == []
    out.write_text(f'{READY}\n10.000000 10.004000\n12.5 12.5015\n13.0')
    assert is_ready(out)
    stalls = read_stalls(out)
    assert stalls == [Stall(10.0, 10.004), Stall(12.5, 12.5015)]
    assert stalls[0].overlaps(10.003, 11.0) and not stalls[0].overlaps(10.004, 11.0)


def test_the_worst_overrun_is_beyond_the_probes_own_sleep() -> None:
    assert worst_overrun([], 0.0005) == 0.0
    got = worst_overrun([Stall(1.0, 1.0015), Stall(2.0, 2.004)], 0.0005)
    assert got == pytest.approx(0.0035)
