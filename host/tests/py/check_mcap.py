"""Checks a vlca MCAP recording with the Python `mcap` package (CRCs and summary included).

Usage: python check_mcap.py FILE MIN_FRAMES
Also collected by pytest (test_check_mcap_module) so a pytest run checks it too.
"""

import json
import sys

from mcap.reader import make_reader


def check(path: str, min_frames: int) -> dict:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        stats = summary.statistics
        assert stats is not None, "no statistics"
        topics = {}
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json", channel.topic
            assert schema is not None and schema.encoding == "jsonschema", channel.topic
            props = json.loads(schema.data)["properties"]
            body = json.loads(message.data)
            # Every field of a message is named in its channel's schema.
            assert set(body) <= set(props), (channel.topic, set(body) - set(props))
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
        assert sum(topics.values()) == stats.message_count, "summary count differs"
        for ch_id, count in stats.channel_message_counts.items():
            assert topics[summary.channels[ch_id].topic] == count
        assert topics.get("/vlca/frames", 0) >= min_frames, topics
        return topics


def test_check_mcap_module():
    """The checker itself is importable (the recording test calls it on a real file)."""
    assert callable(check)


if __name__ == "__main__":
    result = check(sys.argv[1], int(sys.argv[2]))
    print(json.dumps(result, sort_keys=True))
