"""Who may drive the motor: effort is accepted from one publisher, bound at arming (no ROS).

The bridge's effort topic is open to any process on the ROS graph. A second publisher would
be forwarded to the drive (alternating with the controller), and a second stream of zeros
would keep the stale-effort watchdog fed after the controller died. `CommandGate` is the
rule, fed by the node with what rclpy can tell it:

- ``writers``: the endpoint GIDs of every publisher the ROS graph shows on the topic (all
  QoS, so a publisher the subscription cannot match counts too);
- ``matched``: how many writers the subscription's DDS reader is matched with right now
  (``Subscription.get_publisher_count``; DDS delivers no sample before it matches);
- per message, the writer's ``publication_sequence_number`` from the message info.

rclpy 7.1 hands a subscription callback source_timestamp, received_timestamp and the two
sequence numbers, but not the writer's GID, so the binding is enforced by three checks that
together leave no gap for a second writer while armed (where the rmw numbers samples; the
next paragraph says what is left where it does not):

1. ``bind`` (at ~/arm) refuses unless exactly one publisher is on the graph and exactly one
   writer is matched, and records that one GID;
2. every message is accepted only while exactly one writer is matched and its sequence
   number is above the last accepted one (each DDS writer numbers its own samples from 1,
   so a second writer's samples interleave out of order even in the instant before the
   graph shows it);
3. ``check_graph`` (on every matched-event and a periodic timer) faults if the graph shows
   any publisher other than the bound GID.

A message may carry no sequence number: None (the info has none), 0 (a zero-initialised
info) or ``SEQUENCE_NUMBER_UNSUPPORTED`` (UINT64_MAX, what an rmw that does not number its
samples reports; rmw/types.h). That is not a number to compare: the message is accepted on
the match count alone (exactly one matched, else a fault, as for any message) and leaves
the last number as it was, so the sequence check resumes with the next numbered one. On an
rmw that numbers nothing, the binding rests on check 1, the match count and check 3: a
second writer beside the bound one faults with its first sample (DDS matches it before
delivering any) or at the next ``check_graph``; what goes unseen is a writer that replaces
the bound one (the bound one unmatched first) until the next ``check_graph`` shows its GID.

Any violation while bound is a fault (zero torque, IDLE) and unbinds; accepted messages
alone feed the effort watchdog, so a rogue stream can never keep a dead controller's drive
armed. This guards against mistakes on a trusted graph (a stray ``ros2 topic pub``, a second
controller); it does not authenticate anyone: see docs/design/safety.md on SROS2 enclaves.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

# rmw/types.h RMW_MESSAGE_INFO_SEQUENCE_NUMBER_UNSUPPORTED: the publication_sequence_number
# rclpy's message info carries when the rmw does not number samples. Not a number: the
# first such sample would become the highest ever seen and every later one "out of sequence".
SEQUENCE_NUMBER_UNSUPPORTED = (1 << 64) - 1


def gid_text(gid: bytes | Iterable[int]) -> str:
    """A GID as short hex (its last 8 bytes identify the endpoint within a participant)."""
    return bytes(gid).hex()


@dataclass
class Verdict:
    """One message's fate: forward it (``accept``), and a fault reason if one is due."""

    accept: bool
    fault: str | None = None


class CommandGate:
    """Binds the effort stream to one DDS writer at arming and checks every message."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self.bound: bytes | None = None
        self.last_seq: int | None = None
        self.rejected = 0
        self.violations = 0

    # ------------------------------------------------------------ binding

    def bind(self, writers: list[bytes], matched: int) -> str | None:
        """Bind to the one publisher; a refusal reason if there is not exactly one."""
        self.unbind()
        if len(writers) != 1 or matched != 1:
            return (
                f'{len(writers)} publishers on {self.topic} ({matched} matched): exactly '
                f'one (the controller) may drive the motor'
            )
        self.bound = bytes(writers[0])
        return None

    def unbind(self) -> None:
        self.bound = None
        self.last_seq = None

    # ------------------------------------------------------------ checks

    def on_message(self, seq: int | None, matched: int) -> Verdict:
        """Whether one effort message may reach the drive (and feed the watchdog)."""
        if self.bound is None:
            # Disarmed: the value only shows that some controller is alive before arming;
            # nothing is forwarded to the drive while disarmed.
            return Verdict(True)
        if matched != 1:
            return self._violation(f'{matched} publishers matched on {self.topic} while armed')
        if seq is not None and 0 < seq < SEQUENCE_NUMBER_UNSUPPORTED:
            if self.last_seq is not None and seq <= self.last_seq:
                return self._violation(
                    f'effort sample out of sequence ({seq} after '
                    f'{self.last_seq}): a second writer on {self.topic}'
                )
            self.last_seq = seq
        return Verdict(True)

    def check_graph(self, writers: list[bytes], matched: int) -> str | None:
        """A fault reason if anything but the bound writer is on the topic (bound only)."""
        if self.bound is None:
            return None
        others = [w for w in writers if bytes(w) != self.bound]
        if others or matched > 1:
            return self._violation(
                f'second publisher on {self.topic} while armed (graph: {len(writers)}, '
                f'matched: {matched}; other GID {gid_text(others[0]) if others else "?"})'
            ).fault
        return None

    def _violation(self, reason: str) -> Verdict:
        self.rejected += 1
        self.violations += 1
        self.unbind()
        return Verdict(False, reason)
