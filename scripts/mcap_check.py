#!/usr/bin/env python3
"""Open a cpt mission log with the official `mcap` Python reader (PyPI
`mcap`) and print, as JSON, what an outside tool sees: topics with their
message counts, schema encodings, metadata and attachment names. Used by
the test suite to prove the logs open with existing tools."""
import collections
import json
import sys

from mcap.reader import make_reader


def main(path: str) -> None:
    counts = collections.Counter()
    encodings = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            encodings[channel.topic] = [schema.encoding, channel.message_encoding]
            json.loads(message.data)  # every message is JSON
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = sorted(a.name for a in reader.iter_attachments())
    json.dump(
        {
            "counts": counts,
            "encodings": encodings,
            "metadata": metadata,
            "attachments": attachments,
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main(sys.argv[1])
