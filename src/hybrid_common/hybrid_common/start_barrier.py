"""The start barrier of a multi-process graph: no sample goes out before every writer and reader is matched.

Why. The per-step topics are volatile (:mod:`hybrid_common.qos`): a reader gets only what is published
after its writer has matched it. Discovery between processes is pairwise and asymmetric: the lockstep
coordinator seeing every subscription of the graph says nothing about whether, say, the leader plant's
``joint_states`` writer has matched the leader controller's reader yet. Measured on this 2-core machine
with volatile topics and the coordinator's view as the only gate: 9 of 14 short lockstep runs went
wrong, 7 stalled at step 0 (the leader controller never got state t_0, seconds after both nodes were
up) and 2 left a bag without the follower's step 0; with the barrier, 18 of 18 were complete. Only the
writer's own match count proves the writer will deliver.

How. Every node of a graph run (plants, controllers, sensors, the recorder) knows the graph from the
environment variable :data:`GRAPH_ENV` (set by ``hybrid_bringup.graph_runner``): leader, followers and
:class:`~hybrid_common.graph.GraphOptions`. From the graph specification it derives, for its own name
(node names are the role names of :mod:`hybrid_common.graph`: ``/<arm>/plant``, ``/<arm>/controller``,
``/<arm>/sensor``, ``/recorder``), how many readers each of its publishers must have matched and how
many writers each of its subscriptions must have matched, and polls its publishers' and
subscriptions' own match counts. Once every one is met it creates a subscription on the hidden topic
:data:`START_BARRIER_TOPIC`; the coordinator publishes t_0 (lockstep) or the realtime start signal
only once it sees as many subscriptions there as the graph has such nodes
(``arm_sim.clock_node`` parameter ``start_barrier``). Writers matched from their own side and readers
matched from theirs before the first sample: nothing published from t_0 on can miss a reader.

A node started without :data:`GRAPH_ENV` (by hand, in-process tests, a single node on another host)
does not take part: nothing changes for it.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from std_msgs.msg import Empty

from hybrid_common.graph import COORDINATOR, OPERATOR, GraphOptions, graph_topics

GRAPH_ENV = 'HYBRID_GRAPH'
"""Environment variable holding the graph a node is part of (JSON of :class:`GraphDescription`)."""

START_BARRIER_TOPIC = '/_graph/start_barrier'
"""Hidden topic (a token starting with '_': ``ros2 topic list`` omits it) a node subscribes to once it is matched."""

POLL_PERIOD_S = 0.02
"""How often (wall clock) a node re-checks its match counts until the barrier passes."""

REPORT_EVERY_S = 5.0
"""While waiting, a node logs what is not matched yet this often (wall clock)."""


@dataclass(frozen=True)
class GraphDescription:
    """Which graph a node is part of: the leader's and followers' namespaces and the run's options."""

    leader: str
    followers: tuple[str, ...]
    options: GraphOptions = field(default_factory=GraphOptions)

    def to_json(self) -> str:
        return json.dumps({'leader': self.leader, 'followers': list(self.followers), 'options': asdict(self.options)})

    @classmethod
    def from_json(cls, text: str) -> GraphDescription:
        data = json.loads(text)
        return cls(str(data['leader']), tuple(str(f) for f in data['followers']), GraphOptions(**data['options']))

    @classmethod
    def from_env(cls) -> GraphDescription | None:
        """The graph of :data:`GRAPH_ENV`, None when it is not set (the node runs on its own)."""
        text = os.environ.get(GRAPH_ENV)
        return cls.from_json(text) if text else None

    def barrier_nodes(self) -> list[str]:
        """Every node that takes part in the barrier (all but the coordinator and the operator), e.g. 'leader/plant'."""
        names: set[str] = set()
        for t in graph_topics(self.leader, self.followers, self.options).values():
            names.update(t.publishers)
            names.update(t.readers)
        return sorted(_bare(n) for n in names - {COORDINATOR, OPERATOR})

    def expectations(self, node_name: str) -> tuple[dict[str, int], dict[str, int]]:
        """(topic -> readers its publisher must have matched, topic -> writers its subscription must have
        matched) for the node named ``node_name`` ('/follower/controller'); the operator writes nothing here."""
        me = _bare(node_name)
        writes: dict[str, int] = {}
        reads: dict[str, int] = {}
        for name, t in graph_topics(self.leader, self.followers, self.options).items():
            if me in (_bare(p) for p in t.publishers):
                writes[name] = len(t.readers)
            if me in (_bare(r) for r in t.readers):
                reads[name] = len([p for p in t.publishers if p != OPERATOR])
        return writes, reads


def _bare(name: str) -> str:
    return name.strip('/')


class StartBarrier:
    """Polls ``node``'s match counts against ``graph`` and joins :data:`START_BARRIER_TOPIC` once all are met
    (a subscription the node creates later, as the recorder its ``/clock``, is waited for like any other)."""

    def __init__(self, node: Node, graph: GraphDescription) -> None:
        self._node = node
        self._writes, self._reads = graph.expectations(node.get_fully_qualified_name())
        self._last_report = time.monotonic()
        self.passed = False
        self._subscription: Subscription | None = None
        self._timer = node.create_timer(POLL_PERIOD_S, self._poll)

    def missing(self) -> list[str]:
        """What is not matched yet, one phrase each (empty: the barrier can pass)."""
        out = []
        publishers = {p.topic_name: p for p in self._node.publishers}
        for topic, count in self._writes.items():
            pub = publishers.get(topic)
            n = 0 if pub is None else pub.get_subscription_count()
            if n < count:
                out.append(f'publisher {topic}: {n} of {count} readers matched')
        subscriptions: dict[str, list] = {}
        for s in self._node.subscriptions:
            subscriptions.setdefault(s.topic_name, []).append(s)
        for topic, count in self._reads.items():
            subs = subscriptions.get(topic, [])
            n = min((s.get_publisher_count() for s in subs), default=0)
            if not subs or n < count:
                out.append(f'subscription {topic}: {n} of {count} writers matched')
        return out

    def _poll(self) -> None:
        if self.passed:
            return
        missing = self.missing()
        if missing:
            if time.monotonic() - self._last_report >= REPORT_EVERY_S:
                self._last_report = time.monotonic()
                self._node.get_logger().info('start barrier: waiting for ' + '; '.join(missing))
            return
        self.passed = True
        self._timer.cancel()
        self._subscription = self._node.create_subscription(Empty, START_BARRIER_TOPIC, _ignore, QoSProfile(depth=1))
        self._node.get_logger().info('start barrier passed: every publisher and subscription of the graph matched')


def _ignore(_msg: Empty) -> None:
    """Nothing is ever published on the barrier topic: the subscription itself is the signal."""


def join_start_barrier(node: Node) -> StartBarrier | None:
    """Join the graph of :data:`GRAPH_ENV`; None, and nothing done, when it is not set or the node is not one
    of the graph's :meth:`~GraphDescription.barrier_nodes` (the coordinator, which counts them; a viewer)."""
    graph = GraphDescription.from_env()
    if graph is None or _bare(node.get_fully_qualified_name()) not in graph.barrier_nodes():
        return None
    return StartBarrier(node, graph)
