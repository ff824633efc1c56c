"""Read an MCAP file with the official Python reader (`pip install mcap
mcap-protobuf-support`) and print what it found as JSON: topics with their schema names and
message counts, metadata, and whether the file was complete. Every message is decoded with
Google's protobuf runtime through the schema the file carries (its FileDescriptorSet), and a
finished file's chunk and data-section CRCs are checked. A damaged file (a writer killed
mid-run) is streamed up to the damage."""

import json
import sys

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap_protobuf.decoder import DecoderFactory


def count(found: dict, messages) -> None:
    """Tally decoded (schema, channel, message, decoded) into `found`; a message of another
    type than its schema names fails to decode."""
    for schema, channel, message, decoded in messages:
        entry = found["topics"].setdefault(channel.topic, [schema.name if schema else None, 0])
        entry[1] += 1
        found["messages"] += 1
        found["last_log_time"] = max(found["last_log_time"], message.log_time)
        if decoded.DESCRIPTOR.full_name != schema.name:
            raise McapError(f"{channel.topic}: decoded as {decoded.DESCRIPTOR.full_name}, not {schema.name}")
        found["sample"].setdefault(channel.topic, str(decoded)[:400])


def main(path: str) -> None:
    found = {"topics": {}, "metadata": {}, "complete": False, "error": None, "messages": 0, "last_log_time": 0,
             "sample": {}}
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            if summary is None:
                raise McapError("no summary")
            for metadata in reader.iter_metadata():
                found["metadata"][metadata.name] = dict(metadata.metadata)
            count(found, reader.iter_decoded_messages(log_time_order=False))
        # A second pass record by record, as a stream: every chunk's CRC and the data
        # section's CRC in the data-end record, and the same messages.
        streamed = {"topics": {}, "messages": 0, "last_log_time": 0, "sample": {}}
        with open(path, "rb") as stream:
            reader = NonSeekingReader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
            count(streamed, reader.iter_decoded_messages(log_time_order=False))
        if streamed["topics"] != found["topics"]:
            raise McapError(f"streamed {streamed['topics']}, indexed {found['topics']}")
        found["complete"] = True
    except Exception as error:  # noqa: BLE001 - any damage is reported, then the stream is read
        found = {"topics": {}, "metadata": {}, "complete": False, "error": f"{type(error).__name__}: {error}",
                 "messages": 0, "last_log_time": 0, "sample": {}}
        try:
            with open(path, "rb") as stream:
                reader = NonSeekingReader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
                count(found, reader.iter_decoded_messages(log_time_order=False))
        except Exception as stream_error:  # noqa: BLE001
            found["stream_error"] = f"{type(stream_error).__name__}: {stream_error}"
    print(json.dumps(found))


if __name__ == "__main__":
    main(sys.argv[1])
