"""loop_thread.LoopSubscription: messages reach the callback in a thread of its own, the executor
never serves that subscription or its QoS events, a failing callback does not end the loop, and
close() stops the thread."""
from __future__ import annotations

import threading
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from conftest import spin_until
from cylarm_common import node_main
from cylarm_common.interface import QOS
from cylarm_common.loop_thread import LoopSubscription, locked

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
