"""Every message the project sends has a topic type, so `pvf record` keeps it."""

from __future__ import annotations

from pvf.keys import Keys
from pvf.messages import ALL_MESSAGES
from pvf.topics import topic_types


def test_every_message_schema_is_a_recorded_topic() -> None:
    # Review finding: the operator's tare commands had no topic type, and `pvf record`
    # counted them as unknown and dropped them.
    types = topic_types(Keys(namespace="lab1")).values()
    recorded = {tt.type_name for tt in types if tt.encoding == "json"}
    assert [m.__name__ for m in ALL_MESSAGES if m.__name__ not in recorded] == []
