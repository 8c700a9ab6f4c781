#!/usr/bin/env python3
"""Print recorded messages of a bag the way ``ros2 topic echo`` prints live ones (YAML of the fields).

  python scripts/echo_bag.py runs/<run>/bag /follower/force_desired --step 150
  python scripts/echo_bag.py runs/<run>/bag /follower/force_desired --step 150 --field wrench.force.y
  python scripts/echo_bag.py runs/<run>/bag /diagnostics --last

For a machine without a ROS 2 install: the bag is read with rosbags, each message deserialized with
rclpy into its ROS class, so the fields and their order are those ``ros2 topic echo`` shows.
``--step K`` picks the message stamped t_k (header stamp, 10 ms grid by default), ``--last`` the
last one received, otherwise the first; ``--field`` a dotted path below the message, as ``ros2 topic
echo --field`` takes it.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path
from typing import Any

import yaml
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader


def message_class(type_name: str) -> Any:
    """'geometry_msgs/msg/WrenchStamped' -> the rclpy message class."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def plain(value: Any) -> Any:
    """A message as nested dicts and lists, in field order."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {f: plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)) or type(value).__name__ == 'array':
        return [plain(x) for x in value]
    return value


class _Dumper(yaml.SafeDumper):
    """YAML as ros2 prints it: byte fields as escaped one-character strings ("\\0")."""


_Dumper.add_representer(bytes, lambda d, b: d.represent_scalar('tag:yaml.org,2002:str', b.decode('latin1'), style='"'))


def echo(msg: Any, field: str | None = None) -> str:
    value = msg
    for part in field.split('.') if field else []:
        value = getattr(value, part)
    data = plain(value)
    if not isinstance(data, (dict, list)):
        return f'{data}\n---'
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False, allow_unicode=True) + '---'


def pick(bag: Path, topic: str, step: int | None, last: bool, period_ns: int) -> Any:
    """The chosen message of ``topic`` (None if there is none)."""
    chosen = None
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise SystemExit(f'error: {topic} is not in {bag} (topics: {sorted(c.topic for c in reader.connections)})')
        cls = message_class(conns[0].msgtype)
        for _conn, _ts, raw in reader.messages(connections=conns):
            msg = deserialize_message(raw, cls)
            if step is not None:
                stamp = msg.header.stamp
                if (stamp.sec * 1_000_000_000 + stamp.nanosec) != step * period_ns:
                    continue
            chosen = msg
            if not last:
                break
    return chosen


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('bag', type=Path, help='the bag folder')
    p.add_argument('topic')
    p.add_argument('--step', type=int, default=None, help='the message stamped t_k = k T')
    p.add_argument('--last', action='store_true', help='the last message (of step K, with --step)')
    p.add_argument('--field', default=None, help='a dotted path below the message, e.g. wrench.force.y')
    p.add_argument('--period', type=float, default=0.01, help='control period T [s] (default 0.01)')
    args = p.parse_args(argv)
    msg = pick(args.bag, args.topic, args.step, args.last, round(args.period * 1e9))
    if msg is None:
        print(
            f'error: no message on {args.topic}' + (f' stamped step {args.step}' if args.step is not None else ''),
            file=sys.stderr,
        )
        return 1
    print(echo(msg, args.field))
    return 0


if __name__ == '__main__':
    sys.exit(main())
