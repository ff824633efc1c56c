"""Read an MCAP file with the official Python reader (`pip install mcap`) and print what it
found as JSON: topics with their schema names and message counts, metadata, and whether the
file was complete. A damaged file (a writer killed mid-run) is streamed up to the damage."""

import json
import sys

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader


def count(found: dict, messages) -> None:
    """Tally (schema, channel, message) triples into `found`, parsing each message's JSON."""
    for schema, channel, message in messages:
        entry = found["topics"].setdefault(channel.topic, [schema.name if schema else None, 0])
        entry[1] += 1
        found["messages"] += 1
        found["last_log_time"] = max(found["last_log_time"], message.log_time)
        json.loads(message.data)


def main(path: str) -> None:
    found = {"topics": {}, "metadata": {}, "complete": False, "error": None, "messages": 0, "last_log_time": 0}
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            if summary is None:
                raise McapError("no summary")
            for metadata in reader.iter_metadata():
                found["metadata"][metadata.name] = dict(metadata.metadata)
            count(found, reader.iter_messages(log_time_order=False))
            found["complete"] = True
    except Exception as error:  # noqa: BLE001 - any damage is reported, then the stream is read
        found = {"topics": {}, "metadata": {}, "complete": False, "error": f"{type(error).__name__}: {error}",
                 "messages": 0, "last_log_time": 0}
        try:
            with open(path, "rb") as stream:
                count(found, NonSeekingReader(stream).iter_messages(log_time_order=False))
        except Exception as stream_error:  # noqa: BLE001
            found["stream_error"] = f"{type(stream_error).__name__}: {stream_error}"
    print(json.dumps(found))


if __name__ == "__main__":
    main(sys.argv[1])
