"""The follower controller's health report by name: diagnostic keys, values and level (no rclpy).

A :class:`StatusReport` is what ``/diagnostics`` carries for one follower (one
``diagnostic_msgs/DiagnosticStatus``): its ``values`` are ``KeyValue`` pairs with the keys of
:data:`DIAGNOSTIC_KEYS`, all values as text:

==========================  ==================================================================
``step``                    the control step k the report is about (-1: none computed yet)
``mode``                    ``hybrid``, ``override`` (target_wrench sets F_d's force part),
                            ``position`` (pure position mode), ``fault`` (no command published),
                            ``safe`` (a watchdog or guard replaced or modified the law's command)
``flags``                   the step's flags (:data:`hybrid_follower.safety.FLAGS`) by name,
                            ``', '``-separated; ``''`` when none
``dropped``                 messages dropped so far, all reasons
``dropped_<reason>``        dropped so far per reason (:data:`hybrid_common.validation.DROP_REASONS`)
``<flag>_steps``            steps so far with each flag; ``saturated_steps`` = steps in which a
                            joint torque was clipped
``leader_age_s``            t_k minus the stamp of the newest leader sample [s] (``nan`` before one)
``wrench_age_s``            likewise for the wrench
``last_drop_reason``        the reason of the newest dropped message (``''`` before the first): what
                            the sender of a rejected message (a wrong-frame target) reads
``last_drop_topic``         the topic it came on (``''`` for a buffered sample never paired)
``last_drop_detail``        what was wrong with it and what was expected
==========================  ==================================================================

Integers are written in decimal, ages with ``repr`` (shortest round-trip form, ``nan``).
The level is ERROR in mode ``fault``, WARN in mode ``safe`` or with any flag, else OK; the message is
the mode, followed by the flags (``'safe: leader_stale'``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from hybrid_common.validation import DROP_REASONS

from hybrid_follower.safety import FLAG, FLAGS, MODE_FAULT, MODE_SAFE, MODES

LEVEL_OK, LEVEL_WARN, LEVEL_ERROR = 0, 1, 2
"""``diagnostic_msgs/DiagnosticStatus`` levels (OK, WARN, ERROR)."""

FLAG_SEPARATOR = ', '
MODE_BY_NAME = {name: mode for mode, name in MODES.items()}


def dropped_key(reason: str) -> str:
    return f'dropped_{reason}'


def steps_key(flag: str) -> str:
    return f'{flag}_steps'


LAST_DROP_KEYS: tuple[str, ...] = ('last_drop_reason', 'last_drop_topic', 'last_drop_detail')
"""The newest drop's keys (optional when reading: bags recorded before they existed lack them)."""

DIAGNOSTIC_KEYS: tuple[str, ...] = (
    ('step', 'mode', 'flags', 'dropped')
    + tuple(dropped_key(r) for r in DROP_REASONS)
    + tuple(steps_key(f) for f in FLAGS)
    + ('leader_age_s', 'wrench_age_s')
    + LAST_DROP_KEYS
)
"""The keys of a follower's diagnostic values, in the order they are published."""


def flag_bits(names: str) -> int:
    """``'leader_stale, force_limit'`` -> the flag bits (an unknown name raises KeyError)."""
    return sum(FLAG[n.strip()] for n in names.split(',') if n.strip())


@dataclass(frozen=True)
class StatusReport:
    """One follower's state of health at step ``step`` (see the module docstring)."""

    step: int
    mode: int
    flags: int
    dropped_by_reason: Mapping[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    flag_steps: Mapping[str, int] = field(default_factory=lambda: dict.fromkeys(FLAGS, 0))
    leader_age_s: float = math.nan
    wrench_age_s: float = math.nan
    last_drop_reason: str = ''
    last_drop_topic: str = ''
    last_drop_detail: str = ''

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f'mode: expected one of {sorted(MODES)}, got {self.mode!r}')
        if set(self.dropped_by_reason) != set(DROP_REASONS) or set(self.flag_steps) != set(FLAGS):
            raise ValueError('dropped_by_reason and flag_steps must name every drop reason and flag')

    @property
    def dropped(self) -> int:
        return sum(self.dropped_by_reason.values())

    @property
    def saturated_steps(self) -> int:
        return self.flag_steps['saturated']

    @property
    def flag_names(self) -> list[str]:
        return [name for name in FLAGS if self.flags & FLAG[name]]

    @property
    def level(self) -> int:
        if self.mode == MODE_FAULT:
            return LEVEL_ERROR
        return LEVEL_WARN if self.mode == MODE_SAFE or self.flags else LEVEL_OK

    @property
    def message(self) -> str:
        names = self.flag_names
        return MODES[self.mode] + (f': {FLAG_SEPARATOR.join(names)}' if names else '')

    def same_state(self, other: StatusReport | None) -> bool:
        """Mode, flags and every counter equal (the step and the ages may differ)."""
        return (
            other is not None
            and (self.mode, self.flags) == (other.mode, other.flags)
            and dict(self.dropped_by_reason) == dict(other.dropped_by_reason)
            and dict(self.flag_steps) == dict(other.flag_steps)
        )

    def values(self) -> list[tuple[str, str]]:
        """(key, value) pairs in :data:`DIAGNOSTIC_KEYS` order."""
        out = [
            ('step', str(self.step)),
            ('mode', MODES[self.mode]),
            ('flags', FLAG_SEPARATOR.join(self.flag_names)),
            ('dropped', str(self.dropped)),
        ]
        out += [(dropped_key(r), str(self.dropped_by_reason[r])) for r in DROP_REASONS]
        out += [(steps_key(f), str(self.flag_steps[f])) for f in FLAGS]
        out += [('leader_age_s', repr(float(self.leader_age_s))), ('wrench_age_s', repr(float(self.wrench_age_s)))]
        out += [
            ('last_drop_reason', self.last_drop_reason),
            ('last_drop_topic', self.last_drop_topic),
            ('last_drop_detail', self.last_drop_detail),
        ]
        return out

    @classmethod
    def from_values(cls, values: Mapping[str, str]) -> StatusReport:
        """The report a set of diagnostic values describes (what :meth:`values` wrote; ValueError if not)."""
        missing = [k for k in DIAGNOSTIC_KEYS if k not in values and k not in LAST_DROP_KEYS]
        if missing:
            raise ValueError(f'diagnostic values lack {missing}')
        try:
            return cls(
                int(values['step']),
                MODE_BY_NAME[values['mode']],
                flag_bits(values['flags']),
                {r: int(values[dropped_key(r)]) for r in DROP_REASONS},
                {f: int(values[steps_key(f)]) for f in FLAGS},
                float(values['leader_age_s']),
                float(values['wrench_age_s']),
                *(values.get(k, '') for k in LAST_DROP_KEYS),
            )
        except KeyError as exc:
            raise ValueError(f'diagnostic values: unknown mode or flag {exc}') from None
