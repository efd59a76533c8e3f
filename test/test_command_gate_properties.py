"""CommandGate as properties: any run of bind, messages and graph checks (issue 20).

The oracle is the rule as can/command_gate.py's docstring states it, written here as a
small model, not a re-run of the gate's code:

- ``bind`` succeeds only with exactly one publisher on the graph and exactly one matched;
  it binds that writer with no sequence number yet; a refusal leaves the gate unbound;
- unbound, every message is accepted (nothing reaches the drive) and nothing faults;
- bound, a message faults unless exactly one writer is matched and, if it carries a
  sequence number, that number is above the last one accepted since the bind (no number,
  None, 0 or rmw's UINT64_MAX "unsupported", relies on the match count alone and leaves
  the last number as it was: test_safety_branches_core);
- bound, ``check_graph`` faults if the graph shows any writer but the bound one or more
  than one is matched;
- every fault unbinds and counts once in ``rejected`` and ``violations``.

A second writer is modelled as DDS numbers it: from 1, while the bound one goes on from
where it was at arming; their interleavings must fault as soon as one goes back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from fdtsmc_ros.can.command_gate import SEQUENCE_NUMBER_UNSUPPORTED, CommandGate

pytestmark = pytest.mark.pure

# rmw/types.h: RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED (UINT64_MAX), what rclpy's
# message info carries as publication_sequence_number on an rmw that does not number its
# samples; written out here so the oracle does not take the gate's word for it.
SEQ_UNSUPPORTED = (1 << 64) - 1

TOPIC = '/effort_controller/commands'
A, B, C = bytes(range(16)), bytes(range(1, 17)), b'\xee' * 16
SETTINGS = settings(max_examples=200, deadline=None, derandomize=True, database=None)


@dataclass
class Model:
    """What the docstring says the gate holds: the bound writer and the last number."""

    bound: bytes | None = None
    last: int | None = None
    faults: int = 0

    def fault(self) -> None:
        self.bound, self.last = None, None
        self.faults += 1


GIDS = st.sampled_from([A, B, C])
WRITERS = st.lists(GIDS, max_size=3)
MATCHED = st.one_of(st.just(1), st.integers(0, 3))  # mostly the one writer
UNNUMBERED = st.sampled_from([None, 0, SEQ_UNSUPPORTED])
SEQ = st.one_of(UNNUMBERED, st.integers(1, 40))
ONE = st.lists(GIDS, min_size=1, max_size=1)
MSG = st.tuples(st.just('msg'), SEQ, MATCHED)
OPS = st.lists(
    st.one_of(  # a bind that succeeds, and messages, more often than the rest
        st.tuples(st.just('bind'), ONE, st.just(1)),
        st.tuples(st.just('bind'), WRITERS, MATCHED),
        MSG,
        MSG,
        MSG,
        st.tuples(st.just('graph'), st.one_of(ONE, WRITERS), MATCHED),
    ),
    min_size=5,
    max_size=60,
)


@SETTINGS
@given(OPS)
def test_every_verdict_is_the_documented_rule(ops: list[tuple[str, Any, int]]) -> None:
    gate, m = CommandGate(TOPIC), Model()
    for op, arg, matched in ops:
        if op == 'bind':
            reason = gate.bind(arg, matched)
            ok = len(arg) == 1 and matched == 1
            m.bound, m.last = (arg[0] if ok else None), None
            assert (reason is None) == ok, (arg, matched, reason)
            if not ok:
                assert reason is not None and TOPIC in reason and 'exactly one' in reason
        elif op == 'msg':
            v = gate.on_message(arg, matched)
            numbered = arg is not None and 0 < arg < SEQ_UNSUPPORTED
            due = m.bound is not None and (
                matched != 1 or (numbered and m.last is not None and arg <= m.last)
            )
            assert v.accept is (not due) and (v.fault is not None) is due, (arg, matched, m, v)
            if due:
                assert TOPIC in v.fault
                m.fault()
            elif m.bound is not None and numbered:
                m.last = arg
        else:
            fault = gate.check_graph(arg, matched)
            due = m.bound is not None and (any(w != m.bound for w in arg) or matched > 1)
            assert (fault is not None) is due, (arg, matched, m, fault)
            if due:
                assert 'second publisher' in fault and TOPIC in fault
                others = [w for w in arg if w != m.bound]
                assert (others[0].hex() if others else 'other GID ?') in fault
                m.fault()
        assert (gate.bound, gate.last_seq) == (m.bound, m.last), (op, arg, matched)
        assert gate.violations == gate.rejected == m.faults


@st.composite
def two_writers(draw: st.DrawFn) -> tuple[int, list[tuple[str, int]]]:
    """The bound writer A past ``a0`` samples at arming, a second writer B from 1, interleaved."""
    a0 = draw(st.integers(0, 30))
    order = draw(st.lists(st.sampled_from('AB'), min_size=1, max_size=40))
    counts = {'A': a0, 'B': 0}
    stream = []
    for w in order:
        counts[w] += 1
        stream.append((w, counts[w]))
    return a0, stream


@SETTINGS
@given(two_writers())
def test_a_second_writer_faults_as_soon_as_the_numbers_go_back(
    case: tuple[int, list[tuple[str, int]]],
) -> None:
    """Before the graph or the match count shows B (matched 1 throughout, the race).

    The first message whose number is not above every number accepted since arming faults,
    and nothing after it is forwarded; before it, each is forwarded. So B's samples pass
    only while all of them come before A's next one and stay below it.
    """
    a0, stream = case
    gate = CommandGate(TOPIC)
    assert gate.bind([A], 1) is None
    first_bad, high = None, 0  # the rule: each number above every one accepted before
    for i, (_, n) in enumerate(stream):
        if n <= high:
            first_bad = i
            break
        high = n
    for i, (_, n) in enumerate(stream):
        v = gate.on_message(n, 1)
        if first_bad is None or i < first_bad:
            assert v.accept and v.fault is None, (i, stream)
        elif i == first_bad:
            assert not v.accept and f'out of sequence ({n} after ' in v.fault, (i, stream)
            assert gate.bound is None
            break
    assert gate.violations == (first_bad is not None)
    # The writers' view of the same rule: B after A, or A's next number not above B's
    # count, is caught; otherwise B's few samples all came first, below A's next number
    # (forwarded: the window before the match count shows B), or one writer sent alone.
    b_after_a = any(
        w == 'B' and any(u == 'A' for u, _ in stream[:i]) for i, (w, _) in enumerate(stream)
    )
    b_count = sum(1 for w, _ in stream if w == 'B')
    both = {w for w, _ in stream} == {'A', 'B'}
    assert (first_bad is not None) == (both and (b_after_a or b_count >= a0 + 1)), stream


@SETTINGS
@given(
    st.lists(
        st.tuples(st.one_of(UNNUMBERED, st.integers(1, 5)), st.booleans()),
        max_size=80,
    ),
    st.integers(0, 10_000),
)
def test_the_bound_writer_alone_is_never_faulted(
    steps: list[tuple[int | None, bool]], start: int
) -> None:
    """Rising numbers (any gaps), unnumbered samples and graph checks that show only it."""
    gate = CommandGate(TOPIC)
    assert gate.bind([A], 1) is None
    n = start
    for step, graph in steps:
        if step is None or step == 0 or step == SEQ_UNSUPPORTED:
            v = gate.on_message(step, 1)
        else:
            n += step
            v = gate.on_message(n, 1)
        assert v.accept and v.fault is None
        if graph:
            assert gate.check_graph([A], 1) is None and gate.check_graph([], 0) is None
    assert gate.bound == A and gate.violations == gate.rejected == 0


@SETTINGS
@given(st.lists(st.tuples(SEQ, MATCHED, WRITERS), max_size=40))
def test_unbound_everything_is_accepted_and_nothing_faults(
    steps: list[tuple[int | None, int, list[bytes]]],
) -> None:
    gate = CommandGate(TOPIC)
    for seq, matched, writers in steps:
        assert gate.on_message(seq, matched).accept
        assert gate.check_graph(writers, matched) is None
    assert (gate.bound, gate.last_seq, gate.violations, gate.rejected) == (None, None, 0, 0)


def test_the_unsupported_sequence_number_is_rmws_uint64_max() -> None:
    assert SEQUENCE_NUMBER_UNSUPPORTED == SEQ_UNSUPPORTED == 18446744073709551615


def test_an_rmw_without_sequence_numbers_leaves_the_lone_writer_armed() -> None:
    """UINT64_MAX is no number: the lone writer stays armed, and the numbers resume."""
    gate = CommandGate(TOPIC)
    assert gate.bind([A], 1) is None
    for _ in range(3):
        v = gate.on_message(SEQ_UNSUPPORTED, 1)
        assert v.accept and v.fault is None, v.fault
        assert gate.last_seq is None
    assert gate.on_message(7, 1).accept and gate.last_seq == 7
    assert gate.on_message(SEQ_UNSUPPORTED, 1).accept and gate.last_seq == 7
    v = gate.on_message(7, 1)  # another writer's 7th sample: the check is back in force
    assert not v.accept and v.fault == (
        f'effort sample out of sequence (7 after 7): a second writer on {TOPIC}'
    )
    assert gate.violations == gate.rejected == 1


@SETTINGS
@given(
    st.lists(st.sampled_from(['A', 'B', 'graph']), min_size=1, max_size=30),
    st.integers(0, 30),
    st.integers(0, 30),
    st.booleans(),
)
def test_without_numbers_a_second_writer_faults_by_the_match_count_or_the_graph(
    events: list[str], joins: int, lag: int, replaces: bool
) -> None:
    """An rmw that numbers nothing; B is matched at event ``joins``, on the graph ``lag`` later.

    Beside the bound A (matched 2 from then on), the first event after B's match faults,
    a sample of either writer or a graph check. Replacing A (A unmatched and off the graph
    when B matches, so the count stays 1), B's samples are forwarded, the gap the module
    docstring names, until the first graph check that shows B. Samples of a writer that
    is not matched do not exist (DDS delivers none) and are skipped. Every fault unbinds.
    """
    gate = CommandGate(TOPIC)
    assert gate.bind([A], 1) is None
    expect = None
    for i, e in enumerate(events):
        after = i >= joins
        if (e == 'B' and not after) or (e == 'A' and after and replaces):
            continue
        matched = 2 if after and not replaces else 1
        shown = [B] if i >= joins + lag else []
        writers = ([] if replaces and after else [A]) + shown
        if e == 'graph':
            fault = gate.check_graph(writers, matched)
        else:
            fault = gate.on_message(SEQ_UNSUPPORTED, matched).fault
        due = after and (not replaces or (e == 'graph' and bool(shown)))
        assert (fault is not None) is due, (i, events, joins, lag, replaces, fault)
        if due:
            assert TOPIC in fault
            expect = i
            break
    assert gate.bound is (None if expect is not None else A)
    assert gate.violations == gate.rejected == (expect is not None)
