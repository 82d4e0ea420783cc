#!/usr/bin/env python3
"""An independent reader of `slosh export --mcap` (Python's mcap package):
prints {"topic": count, ...} and checks every message against its schema's
properties; with --dump, prints every message instead, one JSON line each
({"topic", "log_time", "msg"}). Used by tests/suite/mcap.rs and
tests/record.rs; exits 1 with a reason on a bad file."""
import json
import sys

from mcap.reader import make_reader

dump = "--dump" in sys.argv[2:]
counts = {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f)
    for schema, channel, message in reader.iter_messages():
        if schema.encoding != "jsonschema" or channel.message_encoding != "json":
            sys.exit(f"{channel.topic}: encodings {schema.encoding}/{channel.message_encoding}")
        props = json.loads(schema.data)["properties"]
        m = json.loads(message.data)
        if set(m) != set(props):
            sys.exit(f"{channel.topic}: fields {sorted(m)} != schema {sorted(props)}")
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if dump:
            # json.dumps writes floats by repr: they round-trip exactly.
            print(json.dumps({"topic": channel.topic, "log_time": message.log_time, "msg": m}))
if not dump:
    print(json.dumps(counts))
