"""Desired force profiles F_d(t) (thesis 5.3-5.5): sums of constant, step, ramp and sine terms."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybrid_common.config import ConfigError, as_float, as_mapping, check_keys, choice

TERM_TYPES = ('constant', 'step', 'ramp', 'sine')
AXES = ('x', 'y', 'z', 'mx', 'my', 'mz')


@dataclass(frozen=True)
class ForceTerm:
    kind: str
    value: float = 0.0  # constant value, step height, ramp slope [N/s] or sine amplitude
    time: float = 0.0  # step time or ramp start [s]
    angular_frequency: float = 0.0  # sine [rad/s]
    phase: float = 0.0  # sine [rad]

    def __call__(self, t: float) -> float:
        if self.kind == 'constant':
            return self.value
        if self.kind == 'step':
            return self.value if t >= self.time else 0.0
        if self.kind == 'ramp':
            return self.value * max(0.0, t - self.time)
        return self.value * math.sin(self.angular_frequency * t + self.phase)


@dataclass(frozen=True)
class ForceProfile:
    """F_d(t) along one task axis (e.g. 10 + 10 u(t - 5) along y, eq. 5.3)."""

    axis: int
    terms: tuple[ForceTerm, ...]

    def magnitude(self, t: float) -> float:
        return sum(term(t) for term in self.terms)

    def wrench(self, t: float) -> np.ndarray:
        """F_d as a 6-vector in the world (constraint) frame."""
        out = np.zeros(6)
        out[self.axis] = self.magnitude(t)
        return out

    @property
    def step_times(self) -> tuple[float, ...]:
        """Times of discontinuities in F_d (metrics exclude the second after each)."""
        return tuple(term.time for term in self.terms if term.kind == 'step' and term.value != 0.0)

    @classmethod
    def zero(cls, axis: int = 1) -> ForceProfile:
        return cls(axis, ())

    @classmethod
    def from_dict(cls, data: object, key: str = 'follower.force_reference') -> ForceProfile:
        data = as_mapping(data, key)
        check_keys(data, key, {'axis', 'terms'})
        axis = AXES.index(choice(data['axis'], f'{key}.axis', AXES))
        if not isinstance(data['terms'], list):
            raise ConfigError(f'{key}.terms: expected a list of terms (possibly empty)')
        terms = []
        for i, term in enumerate(data['terms']):
            tk = f'{key}.terms[{i}]'
            term = as_mapping(term, tk)
            kind = choice(term.get('type'), f'{tk}.type', TERM_TYPES)
            fields = {
                'constant': ({'value'}, set()),
                'step': ({'time', 'height'}, set()),
                'ramp': ({'slope'}, {'start'}),
                'sine': ({'amplitude', 'angular_frequency'}, {'phase'}),
            }[kind]
            check_keys(term, tk, fields[0] | {'type'}, fields[1])
            if kind == 'constant':
                terms.append(ForceTerm(kind, as_float(term['value'], f'{tk}.value')))
            elif kind == 'step':
                height, time = as_float(term['height'], f'{tk}.height'), as_float(term['time'], f'{tk}.time')
                terms.append(ForceTerm(kind, height, time))
            elif kind == 'ramp':
                terms.append(
                    ForceTerm(
                        kind, as_float(term['slope'], f'{tk}.slope'), as_float(term.get('start', 0.0), f'{tk}.start')
                    )
                )
            else:
                terms.append(
                    ForceTerm(
                        kind,
                        as_float(term['amplitude'], f'{tk}.amplitude'),
                        angular_frequency=as_float(term['angular_frequency'], f'{tk}.angular_frequency'),
                        phase=as_float(term.get('phase', 0.0), f'{tk}.phase'),
                    )
                )
        return cls(axis, tuple(terms))
