"""The graph's QoS profiles, defined once: every publisher and subscription uses one of these names.

Which topic uses which profile is written in :mod:`hybrid_common.graph`. The lockstep loop (DESIGN
section 8) only makes progress when every message of a step arrives, and the graph must reproduce
the headless loop bit for bit, so the data path may not lose a sample:

``STATE_QOS``, ``COMMAND_QOS``, ``SENSOR_QOS``
    reliable, keep-last ``HISTORY_DEPTH`` (1000 samples = 10 s of sim time), **transient-local**.
    Reliable because a lost state, wrench or command would stall lockstep (nothing is ever re-sent).
    Depth 1000 because a reliable KEEP_LAST *writer* only re-sends what is still in its history:
    the loop's own readers are at most one step behind, but the recorder is outside the loop and
    may lag by hundreds of steps on a busy machine; with depth 10 it silently lost samples.
    Realtime controllers read with depth 1 (:func:`latest_only`), so they never work through a
    backlog. Transient-local because discovery between two processes is pairwise: the coordinator
    seeing every node matched *to itself* does not prove that e.g. the follower controller is
    already matched to the leader plant when state t_0 goes out; with transient-local the
    late-matched reader still receives it from the writer's history (samples a node already
    processed are ignored by stamp). A transient-local reader is incompatible with a volatile
    writer, so a foreign publisher on these topics must also be transient-local.
    ``SENSOR_QOS`` is deliberately *not* rclpy's ``qos_profile_sensor_data`` (best effort): the
    simulated wrist sensor is part of the deterministic loop.
``CLOCK_QOS``
    the coordinator's writer, the same shape. The coordinator publishes t_0 once the /clock
    subscriptions are matched *as it sees them*; discovery is asymmetric, so a reader (seen on a
    loaded machine: the recorder) can still miss the first samples - transient-local history lets
    the recorder, which reads transient-local, still get them. A transient-local writer is
    compatible with volatile and best-effort readers too, including rclpy's own ``/clock``
    subscription of nodes run with ``use_sim_time``.
``CLOCK_READER_QOS``
    how the plants read ``/clock``: reliable, keep-last 10, volatile, so that any clock source
    matches them; a plant that missed a clock sample gets it again from the coordinator's
    re-announcement (it repeats the current step's clock when nothing has moved for 0.2 s; a
    repeated stamp is idempotent).
``STATUS_QOS``
    the same shape as the data topics: the follower's typed status topics and ``/diagnostics`` are
    part of a run's record (the bag analysis reads F_d and the counters from them), and so are the
    realtime loop-timing topics. With depth 10 a recorder that lagged on a busy machine lost some
    (seen: 194 of 200 steps); volatile, a recorder that the status writer matched a few steps late
    lost the first ones (seen: steps 0-24). A transient-local writer still matches volatile readers
    (``ros2 topic echo`` with its default QoS).
``TARGET_QOS``
    reliable, keep-last 10, volatile: operator input, compatible with any peer.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

HISTORY_DEPTH = 1000
"""Writer history of the recorded topics: 1000 samples, 10 s of sim time at 100 Hz (see the module docstring)."""

OPERATOR_DEPTH = 10
"""History of the volatile profiles (operator input, the plants' /clock reader): nothing there is replayed."""


def recorded_profile() -> QoSProfile:
    """Reliable, transient-local, keep-last :data:`HISTORY_DEPTH`: the shape of every topic a run's record holds."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=HISTORY_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def volatile_profile() -> QoSProfile:
    """Reliable, volatile, keep-last :data:`OPERATOR_DEPTH`: compatible with any writer."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=OPERATOR_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


STATE_QOS = recorded_profile()
"""``joint_states`` and ``joint_state_full`` of both arms."""

COMMAND_QOS = recorded_profile()
"""``joint_command`` of both arms; the coordinator and the recorder read it too."""

SENSOR_QOS = recorded_profile()
"""``wrench`` of the simulated wrist sensor: part of the deterministic loop, so reliable."""

CLOCK_QOS = recorded_profile()
"""``/clock`` as the coordinator writes it (and the recorder reads it)."""

CLOCK_READER_QOS = volatile_profile()
"""``/clock`` as the plants read it: volatile, so any clock source matches (``ros2 bag play --clock``)."""

STATUS_QOS = recorded_profile()
"""The follower's status topics, ``/diagnostics`` and the realtime ``*_loop_timing`` topics."""

TARGET_QOS = volatile_profile()
"""Operator input (``/<follower>/target_wrench``): volatile, so any publisher is compatible."""

PROFILES: dict[str, QoSProfile] = {
    'STATE_QOS': STATE_QOS,
    'COMMAND_QOS': COMMAND_QOS,
    'SENSOR_QOS': SENSOR_QOS,
    'CLOCK_QOS': CLOCK_QOS,
    'CLOCK_READER_QOS': CLOCK_READER_QOS,
    'STATUS_QOS': STATUS_QOS,
    'TARGET_QOS': TARGET_QOS,
}
"""Every profile by the name :mod:`hybrid_common.graph` refers to it with."""


def latest_only(profile: QoSProfile) -> QoSProfile:
    """``profile`` with history depth 1, for subscriptions in realtime mode.

    In realtime a controller must act on the newest state, never work through a backlog of stale
    ones (a queue of 10 would add up to 100 ms of delay after a hiccup). Depth does not affect QoS
    compatibility, so these readers still match the graph's writers.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1, reliability=profile.reliability, durability=profile.durability
    )


def deep(profile: QoSProfile) -> QoSProfile:
    """``profile`` with history :data:`HISTORY_DEPTH`: how the recorder, which may lag the loop, reads."""
    return QoSProfile(
        history=profile.history, depth=HISTORY_DEPTH, reliability=profile.reliability, durability=profile.durability
    )
