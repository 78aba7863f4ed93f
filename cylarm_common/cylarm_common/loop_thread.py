"""A subscription served from its own thread, waiting on nothing but itself.

rclpy's executors rebuild their wait set from every entity of their nodes on each wake-up
(parameter services, timers, guard conditions, event handlers), in Python; for a node in a
control loop that walk costs more than the control update. A `LoopSubscription` takes one
subscription out of the executor's hands and serves it from a dedicated thread whose wait set
holds that subscription, its QoS-event handlers (an incompatible publisher is still reported)
and a stop guard condition only. Everything else of the node (parameter services, timers, other
topics) stays with the executor.

The event handlers must not stay with the executor: with them there, the executor thread woke
on every message of the loop (the middleware appears to signal a subscription's event waiters
on data too) and rebuilt its wait set in Python each time, holding the GIL the loop thread
needs (the README has the profile). In the loop thread they are waited on at most every
`_EVENT_CHECK_NS`, not with every message (docs/design.md §8): a QoS event stays pending
in the middleware until taken, so it is still reported within about a second.

A periodic callback can share the thread (`ticker`): the wait then ends at the tick's deadline
as well, messages that arrived by then are delivered first, and the tick runs on a fixed grid
of steady-clock deadlines. A real-time simulator steps on it, so its step and the commands it
waits for meet in one thread without the executor between them.

The callbacks run in the loop thread. Anything it shares with the node's other callbacks must be
guarded; pass the node's lock as `lock` and take the same lock in those callbacks. rclpy
releases the GIL while either thread waits, so the executor thread costs the loop nothing while
it is idle.
"""
from __future__ import annotations

import atexit
import contextlib
import threading
import time
import weakref

from rclpy.callback_groups import CallbackGroup
from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.serialization import deserialize_message

#: How long one wait may block before the thread re-checks the context (ns).
_WAIT_NS = 500_000_000
#: How often the QoS-event handlers join the wait set (ns).
_EVENT_CHECK_NS = 250_000_000


#: Loop threads started and not closed yet.
_LIVE: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def close_all() -> None:
    """Stop every loop thread still running. Runs at interpreter exit: a daemon thread left
    inside rclpy's C++ wait while the interpreter finalises aborts the process ("terminate
    called without an active exception"), e.g. when Ctrl-C lands between a node's start-up and
    the moment its owner holds it, so nobody calls close()."""
    for loop in list(_LIVE):
        loop.close()


def _drop(wait_set) -> None:
    with contextlib.suppress(Exception):
        wait_set.clear_entities()
        wait_set.destroy_when_not_in_use()


def locked(lock, callback):
    """`callback` run while holding `lock`: for the node's executor-served callbacks."""
    def run_locked(*args):
        with lock:
            return callback(*args)
    return run_locked


class _ServedByLoopThread(CallbackGroup):
    """A callback group no executor runs: its entity is waited on by a LoopSubscription."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class Ticker:
    """A periodic callback served by a LoopSubscription's thread (see `LoopSubscription.ticker`).

    Like an rclpy timer: `cancel()`, `reset()` (restart the period from now) and
    `is_canceled()`, callable from any thread. Deadlines lie on a grid of `period` from the last
    reset; a deadline missed by more than a period is skipped, as rcl timers skip them, and
    counted in `skipped` (an rcl timer does not tell).
    """

    def __init__(self, period: float, callback, wake):
        if not period > 0:
            raise ValueError(f'ticker period must be positive, got {period}')
        self.period_ns = max(1, round(period * 1e9))
        self.callback = callback
        self._wake = wake
        self._next: int | None = time.monotonic_ns() + self.period_ns
        self.skipped = 0  # deadlines passed without a call, since creation

    def cancel(self) -> None:
        self._next = None

    def reset(self) -> None:
        self._next = time.monotonic_ns() + self.period_ns
        self._wake()

    def is_canceled(self) -> bool:
        return self._next is None

    def timeout_ns(self, now: int, longest: int) -> int:
        """How long the loop may wait from `now` before this tick is due."""
        due = self._next
        return longest if due is None else min(longest, max(0, due - now))

    def due(self, now: int) -> bool:
        """True once per deadline reached by `now`; moves the deadline on."""
        due = self._next
        if due is None or now < due:
            return False
        passed = (now - due) // self.period_ns
        self.skipped += passed
        self._next = due + (passed + 1) * self.period_ns
        return True


class LoopSubscription:
    """`node.create_subscription(...)` whose messages `callback` receives in a thread of its own.

    With `read=(parse, on_fields)` the subscription takes serialized messages (bytes, cdr.py):
    `parse(data)` returns the fields that `on_fields(*fields)` receives, or None for a message
    it does not read (another layout), which `callback` then receives deserialized.
    Start with `start()`; `close()` stops and joins the thread (call it before destroying the
    node). An exception from the callback is logged through the node's logger, throttled, and
    the loop goes on: one bad message must not stop the loop.
    """

    def __init__(self, node, msg_type, topic: str, callback, qos, *, lock=None,
                 event_callbacks=None, name: str | None = None, read=None):
        self._node = node
        self._callback = callback
        self._msg_type = msg_type
        self._parse, self._on_fields = read if read is not None else (None, None)
        self._lock = lock if lock is not None else contextlib.nullcontext()
        self.subscription = node.create_subscription(
            msg_type, topic, callback, qos, callback_group=_ServedByLoopThread(),
            event_callbacks=event_callbacks, raw=read is not None)
        self._events = list(self.subscription.event_handlers)
        self._context = node.context
        self._stop = GuardCondition(None, None, self._context)
        self._stopping = False
        self._ticker: Ticker | None = None
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=name or f'loop {topic}')

    def ticker(self, period: float, callback) -> Ticker:
        """Run `callback()` every `period` seconds (steady clock) in the loop thread, under the
        lock, after the messages that arrived by its deadline. One per loop; before `start()`."""
        if self._ticker is not None or self._thread.is_alive():
            raise RuntimeError('one ticker per loop, created before start()')
        self._ticker = Ticker(period, callback, self._wake)
        return self._ticker

    def _wake(self) -> None:
        with contextlib.suppress(Exception):
            self._stop.trigger()

    def start(self) -> 'LoopSubscription':
        _LIVE.add(self)
        self._thread.start()
        return self

    def close(self, timeout: float = 2.0) -> None:
        """Stop the thread and wait for it; safe to call more than once."""
        self._stopping = True
        _LIVE.discard(self)
        with contextlib.suppress(Exception):
            self._stop.trigger()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        with contextlib.suppress(Exception):
            self._stop.destroy()

    def _run(self) -> None:
        sub = self.subscription
        handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
        events = self._events
        ticker = self._ticker
        wait_set = _rclpy.WaitSet(1, 1, 0, 0, 0, len(events), self._context.handle)
        with contextlib.ExitStack() as held:
            try:
                # Held for the thread's life: rclpy defers destroying a handle in use.
                held.enter_context(handle)
                held.enter_context(self._stop.handle)
                held.enter_context(self._context.handle)
                for event in events:
                    held.enter_context(event)
            except Exception:  # the node or context went away before the thread started
                return
            # Runs first on the way out (an ExitStack unwinds last-in first): the wait set lets
            # go of the entities' pointers, and is destroyed, before the handles it points to
            # may be (the node's destroy_node defers theirs until this thread lets them go).
            held.callback(_drop, wait_set)
            next_event_check = 0
            while not self._stopping and self._context.ok():
                now = time.monotonic_ns()
                check_events = bool(events) and now >= next_event_check
                wait_set.clear_entities()
                wait_set.add_subscription(handle)
                wait_set.add_guard_condition(self._stop.handle)
                if check_events:
                    next_event_check = now + _EVENT_CHECK_NS
                    for event in events:
                        event.add_to_wait_set(wait_set)
                timeout = _WAIT_NS if ticker is None else ticker.timeout_ns(now, _WAIT_NS)
                try:
                    wait_set.wait(timeout)
                except Exception:  # the context was shut down while waiting
                    return
                if self._stopping:
                    return
                for event in events if check_events else ():
                    if event.is_ready(wait_set):
                        self._on_event(event)
                while not self._stopping:
                    try:
                        taken = handle.take_message(msg_type, raw)
                    except Exception:
                        return
                    if taken is None:
                        break
                    self.deliver(taken[0])
                if ticker is not None and not self._stopping and ticker.due(time.monotonic_ns()):
                    self._run_guarded(ticker.callback)

    def _on_event(self, event) -> None:
        taken = event.take_data()
        if taken:
            with self._lock:
                event.callback(taken)

    def deliver(self, msg) -> None:
        """One taken message (bytes with `read`) through the callbacks, as the thread does."""
        self._run_guarded(self._callback if self._parse is None else self._from_bytes, msg)

    def _from_bytes(self, data: bytes) -> None:
        fields = self._parse(data)
        if fields is None:
            self._callback(deserialize_message(data, self._msg_type))
        else:
            self._on_fields(*fields)

    def _run_guarded(self, callback, *args) -> None:
        try:
            with self._lock:
                callback(*args)
        except Exception as exc:  # noqa: BLE001 - a callback bug must not end the loop
            if self._stopping or not self._context.ok():
                return  # shut down (Ctrl-C, SIGTERM) while the callback ran: not a failure
            what = 'tick' if callback is not self._callback else 'callback'
            self._node.get_logger().error(
                f'{self.subscription.topic_name}: {what} failed: {exc!r}',
                throttle_duration_sec=2.0)
