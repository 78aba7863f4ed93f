"""loop_thread.LoopSubscription: messages reach the callback in a thread of its own, the executor
never serves that subscription or its QoS events, a failing callback does not end the loop,
close() stops the thread, and a ticker runs on its grid in that thread after the messages due
before it."""
from __future__ import annotations

import struct
import threading
import time

import pytest
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from conftest import spin_until
from cylarm_common import node_main
from cylarm_common.interface import QOS
from cylarm_common.loop_thread import LoopSubscription, Ticker, locked

DEEP = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)  # a burst of 50 fits


def _wait(predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        time.sleep(0.01)
    return predicate()


def test_messages_arrive_in_the_loop_thread_in_order(executor, ros_context):
    node = Node('loop_sub', context=ros_context)
    pub_node = Node('loop_pub', context=ros_context)
    executor.add_node(node)
    executor.add_node(pub_node)
    got, threads = [], set()
    lock = threading.Lock()

    def on_msg(msg):
        assert lock.locked()  # the callback runs holding the node's lock
        threads.add(threading.current_thread().name)
        got.append(msg.data[0])
    loop = LoopSubscription(node, Float64MultiArray, '/loop_test', on_msg, DEEP, lock=lock,
                            name='loop test').start()
    pub = pub_node.create_publisher(Float64MultiArray, '/loop_test', DEEP)
    assert _wait(lambda: pub.get_subscription_count() == 1)
    for i in range(50):
        pub.publish(Float64MultiArray(data=[float(i)]))
    assert _wait(lambda: len(got) == 50), len(got)
    assert got == [float(i) for i in range(50)]
    assert threads == {'loop test'}
    # The executor never takes it: spinning does not deliver anything twice.
    spin_until(executor, lambda: False, timeout=0.2)
    assert len(got) == 50
    loop.close()
    assert not loop._thread.is_alive()
    pub.publish(Float64MultiArray(data=[99.0]))
    time.sleep(0.2)
    assert len(got) == 50  # nothing after close()
    loop.close()  # a second close is harmless


def test_a_failing_callback_is_logged_and_the_loop_goes_on(executor, ros_context):
    node = Node('loop_sub', context=ros_context)
    executor.add_node(node)
    got = []

    def on_msg(msg):
        if msg.data[0] < 0:
            raise ValueError('bad message')
        got.append(msg.data[0])
    loop = LoopSubscription(node, Float64MultiArray, '/loop_test', on_msg, QOS).start()
    pub = node.create_publisher(Float64MultiArray, '/loop_test', QOS)
    assert _wait(lambda: pub.get_subscription_count() == 1)
    for x in (1.0, -1.0, 2.0):
        pub.publish(Float64MultiArray(data=[x]))
    assert _wait(lambda: got == [1.0, 2.0]), got
    loop.close()


def test_read_gives_the_fields_it_parses_and_the_callback_the_messages_it_does_not(
        executor, ros_context):
    """With `read`, each message comes as bytes to the parser: what it reads goes to on_fields,
    what it returns None for reaches the callback as the message rclpy deserializes."""
    from rclpy.serialization import serialize_message
    node = Node('loop_sub', context=ros_context)
    executor.add_node(node)
    parsed, whole = [], []
    one_value = len(serialize_message(Float64MultiArray(data=[0.0])))

    def parse(data):  # reads only a one-value message, as cdr.py reads only its layout
        assert isinstance(data, bytes)
        return struct.unpack('<d', data[-8:]) if len(data) == one_value else None
    loop = LoopSubscription(node, Float64MultiArray, '/loop_test', whole.append, DEEP,
                            read=(parse, parsed.append)).start()
    pub = node.create_publisher(Float64MultiArray, '/loop_test', DEEP)
    assert _wait(lambda: pub.get_subscription_count() == 1)
    sent = [Float64MultiArray(data=[1.0]), Float64MultiArray(data=[2.0, 3.0]),
            Float64MultiArray(data=[4.0])]
    for m in sent:
        pub.publish(m)
    assert _wait(lambda: len(parsed) + len(whole) == 3), (parsed, whole)
    assert parsed == [1.0, 4.0]
    assert [list(m.data) for m in whole] == [[2.0, 3.0]]
    loop.close()


def test_incompatible_qos_is_reported_from_the_loop_thread(executor, ros_context):
    node = Node('loop_sub', context=ros_context)
    executor.add_node(node)
    warned = []
    events = node_main.subscription_events(node, '/loop_test')
    loop = LoopSubscription(node, Float64MultiArray, '/loop_test', lambda m: None, QOS,
                            event_callbacks=events).start()
    # The executor does not wait on the subscription's events: they are the loop thread's.
    assert all(h.callback_group is loop.subscription.callback_group
               for h in loop.subscription.event_handlers)
    handler = loop.subscription.event_handlers[0]
    inner = handler.callback
    handler.callback = lambda event: (warned.append(event), inner(event))
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_publisher(Float64MultiArray, '/loop_test', best_effort)
    assert _wait(lambda: len(warned) > 0), 'no incompatible-QoS event'
    loop.close()


def test_locked_runs_the_callback_holding_the_lock():
    lock = threading.Lock()
    assert locked(lock, lambda x: (lock.locked(), x))(3) == (True, 3)
    assert not lock.locked()


# ------------------------------------------------------------------ the ticker
def test_ticker_deadlines_lie_on_a_grid_and_missed_ones_are_skipped():
    """Ticker.due against deadlines worked out by hand (period 1000 ns from the reset)."""
    woken = []
    t = Ticker(1e-6, None, lambda: woken.append(1))
    t._next = 5000  # as if reset at 4000 ns
    assert t.timeout_ns(4200, 10**9) == 800 and t.timeout_ns(4200, 100) == 100
    assert not t.due(4999) and t.due(5000) and t._next == 6000
    assert not t.due(5999)
    assert t.skipped == 0
    assert t.due(8500) and t._next == 9000  # 6000, 7000, 8000 missed: one call, grid kept
    assert t.skipped == 2  # the call stands for 8000; 6000 and 7000 passed without one
    assert not t.due(8999) and t.timeout_ns(9500, 10**9) == 0
    t.cancel()
    assert t.is_canceled() and not t.due(10**12) and t.timeout_ns(0, 77) == 77
    before = time.monotonic_ns()
    t.reset()
    assert woken == [1] and not t.is_canceled()
    assert before + 1000 <= t._next <= time.monotonic_ns() + 1000
    with pytest.raises(ValueError, match='positive'):
        Ticker(0.0, None, lambda: None)


def test_ticker_runs_in_the_loop_thread_after_the_messages_due_before_it(executor, ros_context):
    node = Node('tick_sub', context=ros_context)
    pub_node = Node('tick_pub', context=ros_context)
    executor.add_node(pub_node)
    events, lock = [], threading.Lock()

    def on_msg(msg):
        events.append(('msg', msg.data[0]))

    def on_tick():
        assert lock.locked() and threading.current_thread().name == 'tick test'
        events.append(('tick', time.monotonic()))
    loop = LoopSubscription(node, Float64MultiArray, '/tick_test', on_msg, DEEP, lock=lock,
                            name='tick test')
    ticker = loop.ticker(0.01, on_tick)
    with pytest.raises(RuntimeError, match='one ticker'):
        loop.ticker(0.01, on_tick)
    loop.start()
    try:
        assert _wait(lambda: sum(e[0] == 'tick' for e in events) >= 20)
        ticks = [t for kind, t in events if kind == 'tick']
        # 100 Hz on a grid: 20 ticks take 19 periods, give or take the wake-up of a busy machine
        assert 0.15 < ticks[19] - ticks[0] < 0.5
        ticker.cancel()
        time.sleep(0.05)
        n = len(events)
        pub = pub_node.create_publisher(Float64MultiArray, '/tick_test', DEEP)
        assert _wait(lambda: pub.get_subscription_count() == 1)
        pub.publish(Float64MultiArray(data=[1.0]))
        assert _wait(lambda: len(events) == n + 1) and events[-1] == ('msg', 1.0)
        time.sleep(0.05)
        assert len(events) == n + 1  # cancelled: no ticks, messages still served
        with lock:  # a message and a due tick wait together: the message is served first
            pub.publish(Float64MultiArray(data=[2.0]))
            time.sleep(0.1)  # the message arrives; the loop thread waits for the lock
            ticker._next = time.monotonic_ns()  # due now, as reset() would make it a period on
        assert _wait(lambda: len(events) >= n + 3)
        assert events[n + 1] == ('msg', 2.0) and events[n + 2][0] == 'tick'
    finally:
        loop.close()
        node.destroy_node()


def test_loops_nobody_closed_are_stopped_by_close_all(ros_context):
    """close_all (registered with atexit) stops every loop still running, so no daemon thread
    is left inside rclpy's wait when the interpreter finalises."""
    from cylarm_common import loop_thread
    node = Node('loop_left_open', context=ros_context)
    loops = [LoopSubscription(node, Float64MultiArray, f'/left_open_{i}', lambda m: None,
                              QOS).start() for i in range(2)]
    assert all(lp in loop_thread._LIVE and lp._thread.is_alive() for lp in loops)
    loops[0].close()
    assert loops[0] not in loop_thread._LIVE and loops[1] in loop_thread._LIVE
    loop_thread.close_all()
    assert not loop_thread._LIVE and not any(lp._thread.is_alive() for lp in loops)
    node.destroy_node()
