"""Checks a vlca MCAP recording with the Python `mcap` package (CRCs and summary included).

Usage: python check_mcap.py FILE MIN_FRAMES [--truncated]

With --truncated the file is one whose recorder was killed (no summary, no footer): it is read
linearly with chunk CRCs checked, up to the record that was being written, and the messages
read before that are counted.
Also collected by pytest (test_check_mcap_module) so a pytest run checks it too.
"""

import json
import sys

from mcap.reader import NonSeekingReader, make_reader


def check_message(schema, channel, message, topics):
    assert channel.message_encoding == "json", channel.topic
    assert schema is not None and schema.encoding == "jsonschema", channel.topic
    props = json.loads(schema.data)["properties"]
    body = json.loads(message.data)
    # Every field of a message is named in its channel's schema.
    assert set(body) <= set(props), (channel.topic, set(body) - set(props))
    topics[channel.topic] = topics.get(channel.topic, 0) + 1


def check(path: str, min_frames: int) -> dict:
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        stats = summary.statistics
        assert stats is not None, "no statistics"
        topics = {}
        for schema, channel, message in reader.iter_messages():
            check_message(schema, channel, message, topics)
        assert sum(topics.values()) == stats.message_count, "summary count differs"
        for ch_id, count in stats.channel_message_counts.items():
            assert topics[summary.channels[ch_id].topic] == count
        assert topics.get("/vlca/frames", 0) >= min_frames, topics
        return topics


def check_truncated(path: str, min_frames: int) -> dict:
    """Reads a truncated recording as far as it goes; returns the counts and where it stopped."""
    topics = {}
    stopped = None
    last_log_time = None
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                check_message(schema, channel, message, topics)
                last_log_time = message.log_time
        except Exception as e:  # the cut-off record: whatever the reader raises for it
            stopped = f"{type(e).__name__}: {e}"
    assert stopped is not None, "a truncated file must end in an incomplete record"
    assert topics.get("/vlca/frames", 0) >= min_frames, topics
    return {
        "topics": topics,
        "messages": sum(topics.values()),
        "last_log_time_ns": last_log_time,
        "stopped": stopped,
    }


def test_check_mcap_module():
    """The checker itself is importable (the recording test calls it on a real file)."""
    assert callable(check) and callable(check_truncated)


if __name__ == "__main__":
    if "--truncated" in sys.argv[3:]:
        result = check_truncated(sys.argv[1], int(sys.argv[2]))
    else:
        result = check(sys.argv[1], int(sys.argv[2]))
    print(json.dumps(result, sort_keys=True))
