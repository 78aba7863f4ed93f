"""The parameter CLI's view of the ROS graph: a hidden node on its own context that discovers
the graph without a daemon, waits for a named node and its parameter services, and calls them
with a timeout (param_cli.py, README "Running the nodes")."""
from __future__ import annotations

import os
import time
from collections import namedtuple

NodeName = namedtuple('NodeName', ('name', 'namespace', 'full_name'))


#: s: a named node and its parameter services are looked for at least this long (ros2's
#: --timeout, default 1 s, assumes a daemon that already holds the graph).
DISCOVERY_TIMEOUT = 5.0


#: s: `list` of all nodes first gives every live participant the time the discovery protocol
#: gives it to answer: it hears this CLI's initial announcements (Fast DDS: 5, 0.1 s apart) and
#: sends its own to every participant it knows once per announcement period (Fast DDS's
#: default, as rmw_fastrtps runs it: 3 s). A shorter wait dropped live nodes whose answer came
#: late (up to 3.3 s here on a loaded machine, with or without a node killed just before).
ANNOUNCED = 0.5 + 3.0


#: s: ... then until the graph has not changed for this long with no participant's nodes
#: pending (their endpoints seen before their node names).
SETTLED = 1.0


LIST_TIMEOUT = 10.0  # s: at most this long for `list` of all nodes to settle


CALL_TIMEOUT = 10.0  # s for a node to answer one request (ros2 waits forever)


SPIN_STEP = 0.05  # s: waits spin in steps this short, so Ctrl-C is served at once


class Session:
    """A hidden node on its own context, after `spin_time` s of discovery."""

    def __init__(self, args):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = self.executor = None
        self.node = rclpy.create_node(
            f'_ros2cli_{os.getpid()}', context=self.context, start_parameter_services=False,
            parameter_overrides=[Parameter('use_sim_time', value=args.use_sim_time)],
            automatically_declare_parameters_from_overrides=True)
        self.own = self.node.get_fully_qualified_name()
        self.started = time.monotonic()  # this participant announces itself from here
        self.pending = 0  # endpoints whose node `settle` last saw unnamed
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_for(args.spin_time)

    def close(self):
        import rclpy
        if self.executor is not None:
            self.executor.shutdown()
        if self.node is not None:
            self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def spin_for(self, seconds: float, done=lambda: False) -> bool:
        """Spin in short steps until done() or `seconds` have passed; returns done()."""
        end = time.monotonic() + seconds
        while not done():
            if time.monotonic() > end:
                return bool(done())
            self.executor.spin_once(timeout_sec=SPIN_STEP)
        return True

    def call(self, node_name: str, future, what: str):
        """The response to a request, or RuntimeError naming the node that did not answer."""
        if not self.spin_for(CALL_TIMEOUT, future.done):
            future.cancel()
            raise RuntimeError(f'Timed out after {CALL_TIMEOUT:g} s waiting for node '
                               f"'{node_name}' to answer {what} (has it exited?)")
        if future.exception() is not None:
            raise RuntimeError(f"Exception while calling {what} service of node '{node_name}': "
                               f'{future.exception()}')
        return future.result()

    def node_names(self, include_hidden: bool):
        return [NodeName(n, ns, ns + ('' if ns.endswith('/') else '/') + n)
                for n, ns in self.node.get_node_names_and_namespaces()
                if include_hidden or (n and not n.startswith('_'))]

    def _graph(self):
        """What discovery has found besides this node: the nodes, the service names, and the
        endpoints of a participant whose nodes are not known yet (rmw names them
        _NODE_NAME_UNKNOWN_ until the participant's node list arrives)."""
        # here, as rclpy: with the session, not for --help or a bad option (interface imports rclpy)
        from cylarm_common.interface import PARAMETER_EVENTS_TOPIC, ROSOUT_TOPIC
        nodes = frozenset(n.full_name for n in self.node_names(True)) - {self.own}
        services = frozenset(name for name, _ in self.node.get_service_names_and_types())
        pending = sum(i.node_name.startswith('_NODE_NAME_UNKNOWN')
                      for topic in (ROSOUT_TOPIC, PARAMETER_EVENTS_TOPIC)
                      for i in self.node.get_publishers_info_by_topic(topic))
        return nodes, services, pending

    def settle(self) -> bool:
        """Wait until ANNOUNCED s have passed since this node started, and the graph has not
        changed for SETTLED s with no participant's nodes pending (at most LIST_TIMEOUT s);
        True if it settled. `pending` is then the count of endpoints whose node is unknown."""
        since = time.monotonic()
        seen = None
        while True:
            now = time.monotonic()
            graph = self._graph()
            self.pending = graph[2]
            if graph != seen:
                seen, since = graph, now
            elif (now - self.started >= ANNOUNCED and not seen[2]
                  and now - since >= SETTLED):
                return True
            if now - self.started > LIST_TIMEOUT:
                return False
            self.executor.spin_once(timeout_sec=SPIN_STEP)

    def client(self, full_name: str, include_hidden: bool, timeout: float):
        """A parameter client once `full_name` and its parameter services are discovered
        (within max(timeout, DISCOVERY_TIMEOUT) s); RuntimeError says which is missing."""
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, full_name)

        def present():
            return full_name in {n.full_name for n in self.node_names(include_hidden)}
        wait = max(timeout, DISCOVERY_TIMEOUT)
        if self.spin_for(wait, lambda: present() and client.services_are_ready()):
            return client
        if not present():
            raise RuntimeError('Node not found')
        raise RuntimeError('Wait for service timed out waiting for parameter services for '
                           f'node {full_name}')
