"""The graph's QoS profiles, defined once: every publisher and subscription uses one of these names.
QoS (defined once here; every publisher and subscription of the graph uses one of these names)
--------------------------------------------------------------------------------------------
The lockstep loop (DESIGN section 8) only makes progress when every message of a step arrives, and
the graph must reproduce the headless loop bit for bit, so the data path may not lose a sample:

``STATE_QOS``, ``COMMAND_QOS``, ``SENSOR_QOS``
    reliable, keep-last 10, **transient-local**. Reliable because a lost state, wrench or command
    would stall lockstep (nothing is ever re-sent). Depth ``HISTORY_DEPTH`` (1000 samples = 10 s of
    sim time) because a reliable KEEP_LAST *writer* only re-sends what is still in its history: the
    loop's own readers are at most one step behind, but the recorder is outside the loop and may
    lag by hundreds of steps on a busy machine; with depth 10 it silently lost samples. Realtime
    controllers read with depth 1 (:func:`latest_only`), so they never work through a backlog.
    Transient-local because discovery between two processes is pairwise: the coordinator seeing
    every node matched *to itself* does not prove that
    e.g. the follower controller is already matched to the leader plant when state t_0 goes out; with
    transient-local the late-matched reader still receives it from the writer's history (samples a
    node already processed are ignored by stamp). A transient-local reader is incompatible with a
    volatile writer, so a foreign publisher on these topics must also be transient-local.
    ``SENSOR_QOS`` is deliberately *not* rclpy's ``qos_profile_sensor_data`` (best effort): the
    simulated wrist sensor is part of the deterministic loop.
``CLOCK_QOS``
    the coordinator's writer: reliable, transient-local, history ``HISTORY_DEPTH``. The coordinator
    publishes t_0 once the /clock subscriptions are matched *as it sees them*; discovery is
    asymmetric, so a reader (seen on a loaded machine: the recorder) can still miss the first
    samples - transient-local history lets the recorder, which reads transient-local, still get
    them. A transient-local writer is compatible with volatile and best-effort readers too,
    including rclpy's own ``/clock`` subscription of nodes run with ``use_sim_time``. The plants read
    volatile (``CLOCK_READER_QOS``) so that any clock source matches them; a plant that missed a
    clock sample gets it again from the coordinator's re-announcement (it repeats the current
    step's clock when nothing has moved for 0.2 s; a repeated stamp is idempotent).
``STATUS_QOS``
    reliable, transient-local, writer history ``HISTORY_DEPTH``: the status is part of a run's
    record (the bag analysis reads F_d from it). With depth 10 a recorder that lagged on a busy
    machine lost some (seen: 194 of 200 steps); volatile, a recorder that the status writer matched
    a few steps late lost the first ones (seen: steps 0-24). A transient-local writer still
    matches volatile readers (``ros2 topic echo``).
``TARGET_QOS``
    reliable, keep-last 10, volatile: operator input, compatible with any peer.

"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

HISTORY_DEPTH = 1000
"""Writer history of the data topics (see the module docstring)."""


STATE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``joint_states`` and ``joint_state_full`` (see the module docstring for the reasons)."""


COMMAND_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``joint_command``: same guarantees as the state; the coordinator listens here too."""


SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``wrench`` of the simulated wrist sensor: part of the deterministic loop, so reliable."""


CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""``/clock``: reliable, transient-local writer history (see the module docstring)."""


CLOCK_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
"""How the plants read /clock: volatile, so any clock source matches (``ros2 bag play --clock``)."""


STATUS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=HISTORY_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Health and analysis topics (``/follower/status``, ``*_loop_timing``)."""


TARGET_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
"""Operator input (``/follower/target_wrench``): volatile so any publisher is compatible."""


CLOCK_TOPIC = '/clock'


def latest_only(profile: QoSProfile) -> QoSProfile:
    """``profile`` with history depth 1, for subscriptions in realtime mode.

    In realtime a controller must act on the newest state, never work through a backlog of stale
    ones (a queue of 10 would add up to 100 ms of delay after a hiccup). Depth does not affect QoS
    compatibility, so these readers still match the graph's writers.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=profile.reliability,
                      durability=profile.durability)
