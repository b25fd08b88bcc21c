"""An MCAP file of the system's messages, with the schemas Foxglove and the mcap CLI read.

CRTK topics are written as their CDR bytes unchanged with ``ros2msg`` schemas from the
rosbags type store; the project's own topics as JSON with their JSON Schemas. Schemas and
channels are registered on a key's first message. No I/O but the file: the recorder
(:mod:`pvf.recorder`) feeds it, in its own thread or in a child process
(:mod:`pvf.mcap_log_process`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import BinaryIO

from mcap.writer import Writer

from hal.crtk.types import TYPESTORE
from pvf.keys import Keys
from pvf.topics import TopicType, topic_types

Record = tuple[str, bytes, int]  # (key expression, payload, log time [ns])


class McapLog:
    """Open ``path`` for writing; :meth:`write` messages; :meth:`finish` once.

    Attributes:
        count: Messages written.
        unknown: Messages dropped because their key has no known type.
    """

    def __init__(self, path: Path, keys: Keys, metadata: dict[str, str] | None = None):
        self.path = Path(path)
        self.types = topic_types(keys)
        self.count = 0
        self.unknown = 0
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._file: BinaryIO = self.path.open("wb")
        self._writer = Writer(self._file)
        self._writer.start(profile="ros2", library="passive-vf")
        if metadata:
            self._writer.add_metadata("passive-vf", metadata)

    def write(self, records: Iterable[Record]) -> None:
        """Append ``records`` in order (log and publish time: the record's time)."""
        add, channel = self._writer.add_message, self._channel
        for key, payload, t_ns in records:
            cid = channel(key)
            if cid is None:
                self.unknown += 1
                continue
            add(cid, log_time=t_ns, data=payload, publish_time=t_ns)
            self.count += 1

    def finish(self) -> None:
        """Write the summary and close the file (idempotent)."""
        if self._file.closed:
            return
        self._writer.finish()
        self._file.close()

    def _channel(self, key: str) -> int | None:
        cid = self._channels.get(key)
        if cid is not None:
            return cid
        tt = self.types.get(key)
        if tt is None:
            return None
        cid = self._writer.register_channel(
            topic="/" + key, message_encoding=tt.encoding, schema_id=self._schema(tt)
        )
        self._channels[key] = cid
        return cid

    def _schema(self, tt: TopicType) -> int:
        if tt.type_name in self._schemas:
            return self._schemas[tt.type_name]
        if tt.encoding == "cdr":
            text, _ = TYPESTORE.generate_msgdef(tt.type_name, ros_version=2)
            sid = self._writer.register_schema(tt.type_name, "ros2msg", text.encode())
        else:
            schema = {} if tt.model is None else tt.model.model_json_schema()
            sid = self._writer.register_schema(
                tt.type_name, "jsonschema", json.dumps(schema).encode()
            )
        self._schemas[tt.type_name] = sid
        return sid
