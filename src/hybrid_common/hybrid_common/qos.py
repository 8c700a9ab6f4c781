"""The graph's QoS profiles, defined once: every publisher and subscription uses one of these names.

Which topic uses which profile is written in :mod:`hybrid_common.graph`. Two requirements meet here:
a default-QoS subscriber (``ros2 topic echo``, ``QoSProfile(depth=10)``) must see *live* data, and the
lockstep loop and the recorder must lose nothing (the loop stalls on a lost sample, the bag must hold
every step, and the graph must reproduce the headless loop bit for bit).

``STATE_QOS``, ``COMMAND_QOS``, ``SENSOR_QOS``, ``CLOCK_QOS``, ``STATUS_QOS`` (every per-step topic)
    reliable, **volatile**, keep-last ``HISTORY_DEPTH`` (1000 samples = 10 s of sim time). Volatile:
    a reader that joins late gets nothing old. ``ros2 topic echo`` asks for transient-local only when
    every publisher offers it (ros2topic's ``choose_qos``), so with volatile writers it prints the
    samples published from the moment it subscribed, not a history 10 s old. Reliable with a deep
    writer history: a matched reader that lags (the recorder on a busy machine, by hundreds of steps)
    still gets every sample, because a reliable KEEP_LAST writer re-sends what is still in its history
    and 1000 samples outlast any lag seen. The recorder loses nothing because it is *matched before
    the first sample*: the lockstep coordinator (and, in realtime, the start signal) publishes t_0
    only once every reader the graph specification lists, the recorder included, is matched, and the
    recorder subscribes to ``/clock`` only once each of its data subscriptions is matched to its
    writer (measured: ``test/test_live_topics.py``). ``SENSOR_QOS`` is deliberately *not* rclpy's
    ``qos_profile_sensor_data`` (best effort): the simulated wrist sensor is part of the deterministic
    loop. Nothing on the live graph is latched: the run's description (URDF, static transforms) is
    written into the bag by the recorder, not published transient-local.
``CLOCK_READER_QOS``
    how the plants read ``/clock``: reliable, keep-last 10, volatile, so that any clock source matches
    them; a plant that missed a clock sample gets it again from the coordinator's re-announcement (it
    repeats the current step's clock when nothing has moved for 0.2 s; a repeated stamp is idempotent).
``TARGET_QOS``
    reliable, keep-last 10, volatile: operator input, compatible with any peer.

Volatile readers match volatile and transient-local writers alike, so a foreign publisher on any of
these topics (a real driver, ``ros2 topic pub``, ``ros2 bag play``) matches whatever durability it offers.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

HISTORY_DEPTH = 1000
"""Writer history of the per-step topics (and the recorder's reader history): 1000 samples, 10 s of sim time at
100 Hz, what a lagging reliable reader may fall behind without losing a sample (see the module docstring)."""

OPERATOR_DEPTH = 10
"""History of the volatile profiles (operator input, the plants' /clock reader): nothing there is replayed."""


def live_profile() -> QoSProfile:
    """Reliable, volatile, keep-last :data:`HISTORY_DEPTH`: every per-step topic (live for a late reader,
    lossless for a matched one that lags)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=HISTORY_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def volatile_profile() -> QoSProfile:
    """Reliable, volatile, keep-last :data:`OPERATOR_DEPTH`: compatible with any writer."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=OPERATOR_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


STATE_QOS = live_profile()
"""``joint_states`` and ``joint_state_full`` of both arms."""

COMMAND_QOS = live_profile()
"""``joint_command`` of both arms; the coordinator and the recorder read it too."""

SENSOR_QOS = live_profile()
"""``wrench`` of the simulated wrist sensor: part of the deterministic loop, so reliable."""

CLOCK_QOS = live_profile()
"""``/clock`` as the coordinator writes it (and the recorder reads it); in realtime it is published at the control
rate for the whole run (:mod:`arm_sim.clock_node`)."""

CLOCK_READER_QOS = volatile_profile()
"""``/clock`` as the plants read it: volatile, so any clock source matches (``ros2 bag play --clock``)."""

STATUS_QOS = live_profile()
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
    compatibility, so these readers still match the graph's writers. Best effort, for the same reason:
    a reliable reader delivers in order, so one sample lost while its process was stopped (a full
    receive queue) held back every newer one until the writer repaired it (measured: the plant got no
    command for 0.5 s after a 2 s SIGSTOP, docs/stalls.md); a best-effort reader takes the newest at
    once. A best-effort reader matches the graph's reliable writers.
    """
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=profile.durability,
    )


def deep(profile: QoSProfile) -> QoSProfile:
    """``profile`` with history :data:`HISTORY_DEPTH`: how the recorder, which may lag the loop, reads."""
    return QoSProfile(
        history=profile.history, depth=HISTORY_DEPTH, reliability=profile.reliability, durability=profile.durability
    )
