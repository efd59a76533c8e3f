"""The tick's CDR fast paths agree byte for byte with rclpy's own (de)serialization."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from fdtsmc_ros.core.joints import STATUS_FIELDS
from fdtsmc_ros.nodes.tick_cdr import Float64ArrayWriter, JointStateView, JointStateWriter


def random_joint_state(rng: np.random.Generator) -> JointState:
    msg = JointState()
    msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    msg.header.frame_id = 'f' * int(rng.integers(0, 7))
    pool = ['slider_to_cart', 'cart_to_pole', '', 'x', 'joint_é', 'abc']
    msg.name = [pool[i] for i in rng.integers(0, len(pool), int(rng.integers(0, 5)))]
    specials = [math.nan, math.inf, -math.inf, 1e308, 0.0, -5e-324]
    for field in ('position', 'velocity', 'effort'):
        setattr(msg, field, [float(specials[rng.integers(0, len(specials))])
                             if rng.random() < 0.2 else float(rng.normal())
                             for _ in range(int(rng.integers(0, 5)))])
    return msg


def test_joint_state_view_reads_what_rclpy_serialized():
    rng = np.random.default_rng(13)
    for _ in range(2000):
        msg = random_joint_state(rng)
        raw = serialize_message(msg)
        view = JointStateView(raw)
        back = deserialize_message(raw, JointState)
        assert view.stamp == back.header.stamp.sec + back.header.stamp.nanosec * 1e-9
        assert view.names() == tuple(back.name)
        np.testing.assert_array_equal(np.array(view.positions), np.array(back.position))
        other = random_joint_state(rng)       # equal keys only ever mean equal names
        if JointStateView(serialize_message(other)).names_key == view.names_key:
            assert list(other.name) == list(back.name)


def test_joint_state_view_refuses_what_is_not_one():
    with pytest.raises(ValueError):
        JointStateView(b'\x00\x00\x00\x00')                      # big-endian or short
    raw = serialize_message(JointState(name=['a'], position=[1.0, 2.0]))
    with pytest.raises(struct.error):
        JointStateView(raw[:46])                                   # positions cut short


@pytest.mark.parametrize('n,label', [(1, ''), (len(STATUS_FIELDS), ','.join(STATUS_FIELDS))])
def test_float64_array_writer_matches_rclpy(n, label):
    template = Float64MultiArray()
    if label:
        template.layout.dim = [MultiArrayDimension(label=label, size=n, stride=n)]
    write = Float64ArrayWriter(template, n)
    rng = np.random.default_rng(n)
    for _ in range(200):
        values = [float(v) for v in rng.normal(size=n)]
        template.data = values
        assert write(*values) == serialize_message(template)
    assert deserialize_message(write(*([math.nan] * n)), Float64MultiArray).layout == \
        template.layout


@pytest.mark.parametrize('names,lengths', [
    (['slider_to_cart', 'cart_to_pole'], (2, 0, 2)),      # the sim's joint states
    (['slider_to_cart', 'cart_to_pole'], (2, 2, 2)),      # its ground truth
    (['a', 'joint_é', ''], (3, 0, 0)), (['abc'], (1, 1, 0)), ([], (0, 0, 1))])
def test_joint_state_writer_matches_rclpy(names, lengths):
    write = JointStateWriter(names, *lengths)
    rng = np.random.default_rng(len(names) + sum(lengths))
    specials = [math.nan, math.inf, -math.inf, 1e308, 0.0, -5e-324, -1e-300]
    for _ in range(300):
        msg = JointState(name=names)
        msg.header.stamp.sec = int(rng.integers(0, 2**31 - 1))
        msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
        arrays = []
        for field, n in zip(('position', 'velocity', 'effort'), lengths):
            values = [float(specials[rng.integers(0, len(specials))]) if rng.random() < 0.2
                      else float(rng.normal()) for _ in range(n)]
            setattr(msg, field, values)
            if n:
                arrays.append(values)
        raw = write(msg.header.stamp.sec, msg.header.stamp.nanosec, *arrays)
        assert raw == serialize_message(msg)
    with pytest.raises(ValueError):
        write(0, 0)                                               # arrays missing
