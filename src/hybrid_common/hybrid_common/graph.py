"""The node graph, specified once: every topic, its message type, QoS profile, writer and readers.

Pure data (no node is created here). The nodes create their publishers and subscriptions from these
entries, the coordinator (``arm_sim.clock_node``) waits for the readers they list, the start barrier
(``hybrid_common.start_barrier``) tells each node of a graph run how many peers each of its publishers
and subscriptions must have matched, and the recorder (``hybrid_bringup.recorder``) records the topics
they list; adding a reader or a topic here changes all of them. The node ids of :class:`GraphTopic`
(``/<arm>/<role>``, ``coordinator``, ``recorder``) are the nodes' names in a graph run.

Names. A topic is either relative, and then exists in the namespace of every arm of the kinds in
``arms`` (``joint_states`` -> ``/leader/joint_states``, ``/follower/joint_states``), or absolute
(``/clock``, ``/diagnostics``). Node roles: :data:`PLANT`, :data:`CONTROLLER` (the leader's tracking
controller on the leader arm, the hybrid controller on a follower arm) and :data:`SENSOR` exist once
per arm; :data:`COORDINATOR`, :data:`RECORDER` and :data:`OPERATOR` (anything outside the graph)
once per graph. A reader reads every arm's instance of a relative topic, or only one kind's
(``of_arm``); the reading node is the role's node on the topic's own arm, or (``on_arms``) that
role's node on every arm of those kinds: "every follower controller reads ``/leader/joint_states``"
is written ``Reader(CONTROLLER, of_arm=LEADER, on_arms=(FOLLOWER,))`` on ``joint_states``.

Conditions. Some topics and readers exist only in one clock mode (``*_loop_timing``: realtime),
with one leader-acceleration source (the follower controllers read ``/leader/joint_state_full``
only when the leader's q̈ is measured) or with one plant engine (the wrist sensor reads the follower's
``joint_states`` and computes the wrench from the builtin wall; on the MuJoCo plant it reads the
plant's own F/T reading ``ft_sensor_raw`` instead): :class:`Condition`, evaluated against :class:`GraphOptions`.

QoS. Each topic names its writer profile in :mod:`hybrid_common.qos`; :meth:`TopicSpec.reader_profile`
gives the profile a reader uses: the topic's (or the reader's own, e.g. the plants' volatile
``/clock`` reader), depth 1 in realtime for the loop's nodes on the loop's data topics (act on the
newest sample), and the deep history for the recorder (it may lag the loop).

Length: over 400 lines, as the whole graph (every topic beside its writer and readers, and the
concrete graph built from them) is kept in this one module on purpose.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped, WrenchStamped
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from hybrid_common.qos import PROFILES, deep, latest_only

LEADER, FOLLOWER = 'leader', 'follower'
ARM_KINDS: tuple[str, ...] = (LEADER, FOLLOWER)
"""The two kinds of arm: one leader, one or more followers."""

CLOCK_MODES: tuple[str, ...] = ('lockstep', 'realtime')
"""``lockstep``: /clock advances when every command of a step has arrived; ``realtime``: wall-clock timers."""
ACCELERATION_SOURCES: tuple[str, ...] = ('measured', 'estimated')
"""Where the follower controllers take q̈_l from: the leader plant's ``joint_state_full`` or a finite difference."""
PLANT_ENGINES: tuple[str, ...] = ('builtin', 'mujoco')
"""The plants' simulator (``plant.engine``, as ``arm_sim.plant.ENGINES``): ``mujoco`` has its own F/T sensor."""

PLANT, CONTROLLER, SENSOR = 'plant', 'controller', 'sensor'
COORDINATOR, RECORDER, OPERATOR = 'coordinator', 'recorder', 'operator'
ARM_ROLES: dict[str, tuple[str, ...]] = {PLANT: ARM_KINDS, CONTROLLER: ARM_KINDS, SENSOR: (FOLLOWER,)}
"""Roles with one node per arm, and the arm kinds that have one."""
GRAPH_ROLES: tuple[str, ...] = (COORDINATOR, RECORDER, OPERATOR)
"""Roles with one node per graph."""
LOOP_ROLES: frozenset[str] = frozenset({PLANT, CONTROLLER, SENSOR})
"""The nodes of the control loop: in realtime they read the loop's data topics newest-only."""


@dataclass(frozen=True)
class GraphOptions:
    """How a graph is run: the clock mode, the followers' q̈_l source, whether a recorder is part of it,
    the plants' engine."""

    clock_mode: str = 'lockstep'
    leader_acceleration: str = 'measured'
    recorder: bool = True
    plant_engine: str = 'builtin'

    def __post_init__(self) -> None:
        if self.clock_mode not in CLOCK_MODES:
            raise ValueError(f'clock_mode: expected one of {list(CLOCK_MODES)}, got {self.clock_mode!r}')
        if self.leader_acceleration not in ACCELERATION_SOURCES:
            raise ValueError(
                f'leader_acceleration: expected one of {list(ACCELERATION_SOURCES)}, got {self.leader_acceleration!r}'
            )
        if self.plant_engine not in PLANT_ENGINES:
            raise ValueError(f'plant_engine: expected one of {list(PLANT_ENGINES)}, got {self.plant_engine!r}')


@dataclass(frozen=True)
class Condition:
    """When a topic or reader exists: None = in any clock mode / with any q̈_l source / on any plant engine."""

    clock_mode: str | None = None
    leader_acceleration: str | None = None
    plant_engine: str | None = None

    def holds(self, options: GraphOptions) -> bool:
        return (
            (self.clock_mode is None or self.clock_mode == options.clock_mode)
            and (self.leader_acceleration is None or self.leader_acceleration == options.leader_acceleration)
            and (self.plant_engine is None or self.plant_engine == options.plant_engine)
        )


ALWAYS = Condition()
REALTIME_ONLY = Condition(clock_mode='realtime')
MEASURED_ACCELERATION_ONLY = Condition(leader_acceleration='measured')
BUILTIN_PLANT_ONLY = Condition(plant_engine='builtin')
MUJOCO_PLANT_ONLY = Condition(plant_engine='mujoco')


@dataclass(frozen=True)
class Reader:
    """One reader of a topic (see the module docstring for ``of_arm`` and ``on_arms``).

    ``qos``: the reader's own profile name, if not the topic's. ``optional``: the reader does not
    wait for a writer before it counts as ready (the recorder: operator input, loop timing).
    """

    role: str
    of_arm: str | None = None
    on_arms: tuple[str, ...] | None = None
    when: Condition = ALWAYS
    qos: str | None = None
    optional: bool = False

    def __post_init__(self) -> None:
        if self.role not in ARM_ROLES and self.role not in GRAPH_ROLES:
            raise ValueError(f'reader role {self.role!r}: unknown')
        if self.of_arm is not None and self.of_arm not in ARM_KINDS:
            raise ValueError(f'reader {self.role!r}: unknown arm kind {self.of_arm!r}')
        if self.on_arms is not None and not set(self.on_arms) <= set(ARM_ROLES.get(self.role, ())):
            raise ValueError(f'reader {self.role!r}: no such node on arms {self.on_arms}')
        if self.qos is not None and self.qos not in PROFILES:
            raise ValueError(f'reader {self.role!r}: unknown QoS profile {self.qos!r}')

    def reads(self, kind: str | None) -> bool:
        """Does this reader read the instance of the topic on an arm of ``kind`` (None: an absolute topic)?"""
        return self.of_arm is None or self.of_arm == kind


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the graph: name, type, writer profile, writer role and readers.

    ``arms``: for a relative name the arm kinds whose namespace has the topic; for an absolute name
    with a per-arm writer (``/diagnostics``) the arms whose writer publishes on it. ``loop``: part of
    the lockstep data path (the coordinator waits for every reader; realtime loop nodes read it
    newest-only).
    """

    name: str
    msg_type: type
    qos: str
    publisher: str
    readers: tuple[Reader, ...]
    doc: str
    arms: tuple[str, ...] = ()
    when: Condition = ALWAYS
    loop: bool = False

    def __post_init__(self) -> None:
        if self.qos not in PROFILES:
            raise ValueError(f'{self.name}: unknown QoS profile {self.qos!r}')
        if self.publisher in ARM_ROLES:
            if not self.arms or not set(self.arms) <= set(ARM_ROLES[self.publisher]):
                raise ValueError(f'{self.name}: no {self.publisher} on arms {self.arms}')
        elif self.publisher not in GRAPH_ROLES:
            raise ValueError(f'{self.name}: unknown publisher role {self.publisher!r}')
        if not self.absolute and not self.arms:
            raise ValueError(f'{self.name}: a relative topic needs the arms whose namespace has it')
        for r in self.readers:
            if r.role in ARM_ROLES and r.on_arms is None:  # the node on the topic's own arm
                kinds = [r.of_arm] if r.of_arm else list(self.arms)
                if self.absolute or not set(kinds) <= set(ARM_ROLES[r.role]):
                    raise ValueError(f'{self.name}: no {r.role} on the arms {kinds} to read it')

    @property
    def absolute(self) -> bool:
        return self.name.startswith('/')

    @property
    def type_name(self) -> str:
        """The ROS 2 type name, e.g. ``sensor_msgs/msg/JointState`` (what a bag connection records)."""
        return f'{self.msg_type.__module__.split(".")[0]}/msg/{self.msg_type.__name__}'

    @property
    def profile(self) -> QoSProfile:
        """The writer's QoS profile."""
        return PROFILES[self.qos]

    def in_namespace(self, namespace: str) -> str:
        """The absolute name in an arm's namespace (an absolute topic is its own name)."""
        return self.name if self.absolute else f'/{namespace.strip("/")}/{self.name}'

    def reader(self, role: str) -> Reader:
        for r in self.readers:
            if r.role == role:
                return r
        raise KeyError(f'{self.name}: {role!r} is not a reader of this topic')

    def reader_profile(self, role: str, clock_mode: str = 'lockstep') -> QoSProfile:
        """The QoS profile with which ``role`` subscribes (see the module docstring)."""
        r = self.reader(role)
        profile = PROFILES[r.qos or self.qos]
        if role == RECORDER:
            return deep(profile)
        if clock_mode == 'realtime' and self.loop and role in LOOP_ROLES:
            return latest_only(profile)
        return profile


def _data(
    name: str,
    msg_type: type,
    qos: str,
    publisher: str,
    readers: tuple[Reader, ...],
    doc: str,
    arms: tuple[str, ...] = ARM_KINDS,
    when: Condition = ALWAYS,
) -> TopicSpec:
    """A topic of the lockstep data path."""
    return TopicSpec(name, msg_type, qos, publisher, readers, doc, arms=arms, when=when, loop=True)


def _status(name: str, msg_type: type, doc: str) -> TopicSpec:
    """A typed status topic of each follower controller (recorded: the bag analysis reads it)."""
    return TopicSpec(name, msg_type, 'STATUS_QOS', CONTROLLER, (Reader(RECORDER),), doc, arms=(FOLLOWER,))


def _loop_timing(name: str, publisher: str) -> TopicSpec:
    return TopicSpec(
        name,
        Float64MultiArray,
        'STATUS_QOS',
        publisher,
        (Reader(RECORDER, optional=True),),
        "realtime: the node's own loop timing rows (hybrid_common.loop_timing), about once a second",
        arms=ARM_ROLES[publisher],
        when=REALTIME_ONLY,
    )


JOINT_STATES = _data(
    'joint_states',
    JointState,
    'STATE_QOS',
    PLANT,
    (
        Reader(CONTROLLER),  # the arm's own controller
        Reader(CONTROLLER, of_arm=LEADER, on_arms=(FOLLOWER,)),  # every follower controller: q_l, q̇_l
        Reader(SENSOR, of_arm=FOLLOWER, when=BUILTIN_PLANT_ONLY),  # the wrist sensor: the wrench of this state
        Reader(RECORDER),
    ),
    'q, q̇, effort = torque being applied; stamp = sim time t_k of the state',
)
JOINT_STATE_FULL = _data(
    'joint_state_full',
    JointTrajectory,
    'STATE_QOS',
    PLANT,
    (
        Reader(CONTROLLER, of_arm=LEADER, on_arms=(FOLLOWER,), when=MEASURED_ACCELERATION_ONLY),  # measured q̈_l
        Reader(RECORDER),
    ),
    'one point: q, q̇, measured q̈, effort; stamp t_k',
)
JOINT_COMMAND = _data(
    'joint_command',
    JointState,
    'COMMAND_QOS',
    CONTROLLER,
    (Reader(PLANT), Reader(COORDINATOR), Reader(RECORDER)),
    'effort = τ for the state stamped t_k; stamp t_k',
)
FT_SENSOR_RAW = _data(
    'ft_sensor_raw',
    WrenchStamped,
    'SENSOR_QOS',
    PLANT,
    (Reader(SENSOR), Reader(RECORDER)),
    "the MuJoCo plant's raw F/T reading: wrench on the sensor, sensor frame; stamp t_k of the state",
    arms=(FOLLOWER,),
    when=MUJOCO_PLANT_ONLY,
)
WRENCH = _data(
    'wrench',
    WrenchStamped,
    'SENSOR_QOS',
    SENSOR,
    (Reader(CONTROLLER), Reader(RECORDER)),
    'wrench on the sensor, sensor frame; stamp = the state measured',
    arms=(FOLLOWER,),
)
TARGET_WRENCH = TopicSpec(
    'target_wrench',
    WrenchStamped,
    'TARGET_QOS',
    OPERATOR,
    (Reader(CONTROLLER), Reader(RECORDER, optional=True)),
    "optional runtime override of F_d's force part, world frame; all-NaN force clears it",
    arms=(FOLLOWER,),
)
FORCE = _status('force', WrenchStamped, 'F: measured wrench applied to the environment, world frame; stamp t_k')
FORCE_DESIRED = _status('force_desired', WrenchStamped, 'F_d used at step k (after override, hold, force limit)')
FORCE_ERROR = _status('force_error', WrenchStamped, 'F_e = F_d - F (4.22)')
POSE_ERROR = _status('pose_error', TwistStamped, 'X_e = X_l - X (4.21): linear = position, angular = [φ, θ, ψ]')
VELOCITY_ERROR = _status(
    'velocity_error', TwistStamped, 'Ẋ_e = Ẋ_l - Ẋ (4.23): linear = ṗ, angular = Euler rates [φ̇, θ̇, ψ̇]'
)
DIAGNOSTICS = TopicSpec(
    '/diagnostics',
    DiagnosticArray,
    'STATUS_QOS',
    CONTROLLER,
    (Reader(RECORDER),),
    "each follower controller's mode, flags, counters and input ages",
    arms=(FOLLOWER,),
)
PLANT_DIAGNOSTICS = TopicSpec(
    '/diagnostics',
    DiagnosticArray,
    'STATUS_QOS',
    PLANT,
    (Reader(RECORDER),),
    "realtime: each plant's stall and watchdog counters (hybrid_common.node_status; hardware_id <arm>/plant)",
    arms=ARM_ROLES[PLANT],
    when=REALTIME_ONLY,
)
CLOCK = TopicSpec(
    '/clock',
    Clock,
    'CLOCK_QOS',
    COORDINATOR,
    (Reader(PLANT, on_arms=ARM_KINDS, qos='CLOCK_READER_QOS'), Reader(RECORDER)),
    'sim time t_k, the single source',
)
PLANT_LOOP_TIMING = _loop_timing('plant_loop_timing', PLANT)
CONTROLLER_LOOP_TIMING = _loop_timing('controller_loop_timing', CONTROLLER)
SENSOR_LOOP_TIMING = _loop_timing('sensor_loop_timing', SENSOR)

TOPICS: tuple[TopicSpec, ...] = (
    CLOCK,
    JOINT_STATES,
    JOINT_STATE_FULL,
    JOINT_COMMAND,
    FT_SENSOR_RAW,
    WRENCH,
    TARGET_WRENCH,
    FORCE,
    FORCE_DESIRED,
    FORCE_ERROR,
    POSE_ERROR,
    VELOCITY_ERROR,
    DIAGNOSTICS,
    PLANT_DIAGNOSTICS,
    PLANT_LOOP_TIMING,
    CONTROLLER_LOOP_TIMING,
    SENSOR_LOOP_TIMING,
)
"""Every topic of the graph."""

STATUS_TOPICS: tuple[TopicSpec, ...] = (FORCE, FORCE_DESIRED, FORCE_ERROR, POSE_ERROR, VELOCITY_ERROR)
"""The follower controller's typed per-step status (with :data:`DIAGNOSTICS` for mode, flags and counters)."""


@dataclass(frozen=True)
class GraphTopic:
    """One topic of a concrete graph: absolute name, its spec, and the nodes that write and read it.

    Nodes are named ``/<namespace>/<role>`` (per-arm roles) or ``<role>`` (coordinator, recorder, operator).
    """

    name: str
    spec: TopicSpec
    publishers: tuple[str, ...]
    readers: tuple[str, ...]


def node_id(role: str, namespace: str | None = None) -> str:
    return f'/{namespace.strip("/")}/{role}' if role in ARM_ROLES and namespace is not None else role


def _readers(
    spec: TopicSpec, kind: str | None, namespace: str | None, arms: dict[str, list[str]], options: GraphOptions
) -> list[str]:
    out = []
    for r in spec.readers:
        if not r.reads(kind) or not r.when.holds(options) or (r.role == RECORDER and not options.recorder):
            continue
        if r.role in GRAPH_ROLES:
            out.append(node_id(r.role))
        elif r.on_arms is None:
            out.append(node_id(r.role, namespace))
        else:
            out.extend(node_id(r.role, ns) for arm in r.on_arms for ns in arms[arm])
    return out


def graph_topics(
    leader: str, followers: Sequence[str], options: GraphOptions = GraphOptions()
) -> dict[str, GraphTopic]:
    """Every topic of one leader and the given follower namespaces, by absolute name, in :data:`TOPICS` order."""
    arms = {LEADER: [leader.strip('/')], FOLLOWER: [f.strip('/') for f in followers]}
    out: dict[str, GraphTopic] = {}
    for spec in TOPICS:
        if not spec.when.holds(options):
            continue
        instances = [(kind, ns) for kind in spec.arms for ns in arms[kind]] if spec.arms else [(None, None)]
        for kind, ns in instances:
            name = spec.name if ns is None else spec.in_namespace(ns)
            publisher = node_id(spec.publisher, ns)
            if spec.absolute:
                kind = ns = None  # one topic, whichever arm's node writes it
            readers = _readers(spec, kind, ns, arms, options)
            if name in out:  # an absolute topic written by a node on every arm (/diagnostics)
                previous = out[name]
                publisher_list = (*previous.publishers, publisher)
                reader_list = tuple(dict.fromkeys((*previous.readers, *readers)))
                out[name] = GraphTopic(name, spec, publisher_list, reader_list)
            else:
                out[name] = GraphTopic(name, spec, (publisher,), tuple(dict.fromkeys(readers)))
    return out


def expected_readers(topics: dict[str, GraphTopic], loop_only: bool = True) -> dict[str, int]:
    """Topic -> number of subscriptions the graph has on it (``loop_only``: the lockstep data path)."""
    return {name: len(t.readers) for name, t in topics.items() if t.readers and (t.spec.loop or not loop_only)}
