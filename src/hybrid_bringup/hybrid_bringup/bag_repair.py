"""Make the bag of a run whose recorder was killed openable again, and rewrite a bag with topics added
(:func:`rewrite_bag`; rosbags only, no rclpy).

What ``rosbags`` needs to open a rosbag2 MCAP bag: ``metadata.yaml`` in the bag folder (topics,
counts, file list; ``rosbags.rosbag2.Reader`` refuses a folder without it) and an MCAP file that
ends with a valid footer (``McapReader`` seeks to the last 37 bytes and checks the end magic, then
uses the summary section for the chunk index). The rosbags writer produces both only in
``close()``; a SIGKILLed recorder leaves an MCAP file that stops after its last complete chunk
(or in the middle of one) with neither summary nor footer, and no ``metadata.yaml``.

:func:`salvage_bag` reads such a file sequentially with the small record reader below (MCAP
records are ``opcode u8, length u64, body``; chunks hold the same records, uncompressed or zstd),
stops at the first incomplete record, and writes a new, complete bag with the rosbags ``Writer``
(same topics, types, receive timestamps and raw CDR bytes) in place of the old one; the damaged
folder is kept beside it as ``<bag>.partial``. The recorder closes and flushes a chunk every
:data:`hybrid_bringup.recorder.FLUSH_PERIOD_S`, so at most that much of the recording before the
kill is lost.
"""

from __future__ import annotations

import shutil
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06


class BagRepairError(RuntimeError):
    """The bag folder cannot be salvaged (no MCAP file, not MCAP, unknown compression)."""


@dataclass
class McapContent:
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)  # id -> (name, encoding, data)
    channels: dict[int, tuple[int, str, str]] = field(default_factory=dict)  # id -> (schema id, topic, encoding)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # (channel id, log time ns, data)
    complete: bool = False  # a footer was found
    bytes_read: int = 0
    bytes_total: int = 0


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from('<I', buf, pos)
    return bytes(buf[pos + 4 : pos + 4 + n]).decode(), pos + 4 + n


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        try:
            import zstandard
        except ImportError as exc:
            raise BagRepairError('chunk compressed with zstd, but the zstandard module is missing') from exc
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    raise BagRepairError(f'unsupported chunk compression {compression!r}')


def _records(buf: memoryview, content: McapContent, top_level: bool) -> int:
    """Parse records from ``buf`` into ``content``; returns the offset after the last complete record."""
    pos = 0
    end = len(buf)
    while pos + 9 <= end:
        op = buf[pos]
        (length,) = struct.unpack_from('<Q', buf, pos + 1)
        body_start = pos + 9
        if body_start + length > end:
            break  # truncated record: the kill happened while it was written
        body = buf[body_start : body_start + length]
        try:
            if op == OP_SCHEMA:
                (sid,) = struct.unpack_from('<H', body, 0)
                name, p = _string(body, 2)
                encoding, p = _string(body, p)
                (n,) = struct.unpack_from('<I', body, p)
                content.schemas[sid] = (name, encoding, bytes(body[p + 4 : p + 4 + n]))
            elif op == OP_CHANNEL:
                cid, sid = struct.unpack_from('<HH', body, 0)
                topic, p = _string(body, 4)
                encoding, p = _string(body, p)
                content.channels[cid] = (sid, topic, encoding)
            elif op == OP_MESSAGE:
                cid, _seq, log_time, _pub = struct.unpack_from('<HIQQ', body, 0)
                content.messages.append((cid, log_time, bytes(body[22:])))
            elif op == OP_CHUNK and top_level:
                _start, _end, size, _crc = struct.unpack_from('<QQQI', body, 0)
                compression, p = _string(body, 28)
                (n,) = struct.unpack_from('<Q', body, p)
                inner = _decompress(bytes(body[p + 8 : p + 8 + n]), compression, size)
                _records(memoryview(inner), content, top_level=False)
            elif op == OP_FOOTER and top_level:
                content.complete = True
                return body_start + length
        except struct.error:
            break  # a record that lies about its content: stop here
        pos = body_start + length
    return pos


def read_mcap(path: Path) -> McapContent:
    """Every schema, channel and message of an MCAP file, read sequentially up to the first damage."""
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise BagRepairError(f'{path}: not an MCAP file')
    content = McapContent(bytes_total=len(data))
    buf = memoryview(data)[len(MAGIC) :]
    content.bytes_read = len(MAGIC) + _records(buf, content, top_level=True)
    return content


def bag_opens(bag: Path) -> bool:
    """True if rosbags can open the bag and read its message list."""
    try:
        with Reader(bag) as reader:
            _ = reader.message_count
        return True
    except Exception:  # rosbags raises several error types for a damaged bag
        return False


@dataclass
class SalvageReport:
    messages: int
    topics: dict[str, int]
    bytes_discarded: int
    damaged_copy: Path

    def summary(self) -> str:
        return (
            f'{self.messages} messages on {len(self.topics)} topics recovered '
            f'({self.bytes_discarded} trailing bytes unreadable); the damaged original is in {self.damaged_copy}'
        )


def salvage_bag(bag: Path) -> SalvageReport:
    """Rebuild ``bag`` (a rosbag2 MCAP folder) from its MCAP records; see the module docstring."""
    bag = Path(bag)
    mcaps = sorted(bag.glob('*.mcap'))
    if not mcaps:
        raise BagRepairError(f'{bag}: no .mcap file to salvage')
    contents = [read_mcap(m) for m in mcaps]
    damaged = bag.with_name(bag.name + '.partial')
    if damaged.exists():
        shutil.rmtree(damaged)
    bag.rename(damaged)
    store = get_typestore(Stores.ROS2_JAZZY)
    topics: dict[str, int] = {}
    total = 0
    writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    try:
        for content in contents:
            connections = {}
            for cid, (sid, topic, _enc) in content.channels.items():
                msgtype = content.schemas[sid][0] if sid in content.schemas else None
                if msgtype is None:
                    continue
                existing = next((c for c in writer.connections if c.topic == topic and c.msgtype == msgtype), None)
                connections[cid] = existing or writer.add_connection(topic, msgtype, typestore=store)
                topics.setdefault(topic, 0)
            for cid, log_time, data in content.messages:
                conn = connections.get(cid)
                if conn is None:
                    continue
                writer.write(conn, log_time, data)
                topics[conn.topic] += 1
                total += 1
    finally:
        writer.close()
    discarded = sum(c.bytes_total - c.bytes_read for c in contents)
    return SalvageReport(total, topics, discarded, damaged)


@dataclass(frozen=True)
class AddedTopic:
    """A topic :func:`rewrite_bag` adds: name, ROS type, and whether ``ros2 bag play`` should latch it
    (offered transient-local, depth 1: a description or static transforms a late subscriber needs)."""

    name: str
    msgtype: str
    latched: bool = False


def _offered(latched: bool) -> list[Qos]:
    """The QoS a bag connection records as offered (``ros2 bag play`` publishes with it)."""
    durability = QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE
    unset = QosTime(sec=0, nsec=0)
    return [
        Qos(
            QosHistory.KEEP_LAST,
            1 if latched else 100,
            QosReliability.RELIABLE,
            durability,
            unset,
            unset,
            QosLiveliness.AUTOMATIC,
            unset,
            False,
        )
    ]


Derived = Callable[[str, int, bytes], Iterable[tuple[str, bytes]]]
"""(topic, log time, raw CDR) of a recorded message -> the (added topic, CDR) messages that follow it."""


def rewrite_bag(bag: Path, topics: Sequence[AddedTopic], head: Sequence[tuple[str, bytes]], derived: Derived) -> int:
    """Rewrite ``bag`` (a rosbag2 MCAP folder) in place with ``topics`` added; returns the messages added.

    ``head`` is written first, at the bag's start time; then every recorded message (same topic, type,
    log time and raw bytes, in log-time order), each followed by what ``derived`` makes of it, at the
    same log time. The MCAP file keeps its name (a viewer opening it sees the added topics). The
    original is kept as ``<bag>.orig`` until the new bag is closed, and restored if writing fails.
    """
    bag = Path(bag)
    original = bag.with_name(bag.name + '.orig')
    if original.exists():
        shutil.rmtree(original)
    bag.rename(original)
    store = get_typestore(Stores.ROS2_JAZZY)
    added = 0
    try:
        with Reader(original) as reader:
            writer = Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP)
            writer.open()
            try:
                copies = {
                    c.id: writer.add_connection(
                        c.topic,
                        c.msgtype,
                        typestore=store,
                        offered_qos_profiles=getattr(c.ext, 'offered_qos_profiles', ()),
                    )
                    for c in reader.connections
                }
                new = {
                    t.name: writer.add_connection(
                        t.name, t.msgtype, typestore=store, offered_qos_profiles=_offered(t.latched)
                    )
                    for t in topics
                }
                for topic, data in head:
                    writer.write(new[topic], reader.start_time, data)
                    added += 1
                for conn, log_time, raw in reader.messages():
                    writer.write(copies[conn.id], log_time, raw)
                    for topic, data in derived(conn.topic, log_time, raw):
                        writer.write(new[topic], log_time, data)
                        added += 1
            finally:
                writer.close()
    except BaseException:
        if bag.exists():
            shutil.rmtree(bag)
        original.rename(bag)
        raise
    shutil.rmtree(original)
    return added
