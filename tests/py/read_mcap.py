#!/usr/bin/env python3
"""Reads a covey recording with the independent `mcap` package and prints what it holds as
JSON: the schemas and channels, message counts per topic, the covey.run metadata, the chunks'
compression, the first problems found (a channel without a schema, a SceneUpdate or Log message
that does not validate against the JSON schema the file carries, a sample whose header fields
differ from its bytes), and the metrics messages. Used by tests/tests/record.rs."""
import json
import struct
import sys

import jsonschema
from mcap.reader import make_reader

STATE = "covey::RobotStateSample"
GRAPH = "covey::GraphSample"


def schema_size(text):
    for line in text.splitlines():
        if line.startswith("size "):
            return int(line.split()[1])
    return None


def main(path):
    out = {"problems": [], "counts": {}, "metrics": [], "schemas": {}, "logs": []}
    validators = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out["chunks"] = len(summary.chunk_indexes)
        out["compression"] = sorted({c.compression for c in summary.chunk_indexes})
        out["channels"] = {c.topic: {"schema": summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else None,
                                     "encoding": c.message_encoding} for c in summary.channels.values()}
        for c in summary.channels.values():
            if c.schema_id == 0 or c.schema_id not in summary.schemas:
                out["problems"].append(f"channel {c.topic} has no schema")
        for s in summary.schemas.values():
            out["schemas"][s.name] = {"encoding": s.encoding, "data": s.data.decode("utf-8")}
        out["statistics"] = {summary.channels[k].topic: v for k, v in summary.statistics.channel_message_counts.items()}
        out["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages():
            out["counts"][channel.topic] = out["counts"].get(channel.topic, 0) + 1
            if schema.name in (STATE, GRAPH):
                size = schema_size(schema.data.decode())
                if len(message.data) != size:
                    out["problems"].append(f"{channel.topic}: {len(message.data)} bytes, schema says {size}")
                    continue
                seq_at, pub_at = (24, 40) if schema.name == STATE else (24, 32)
                seq = struct.unpack_from("<Q", message.data, seq_at)[0]
                pub = struct.unpack_from("<Q", message.data, pub_at)[0]
                if message.sequence != seq % 2**32 or message.publish_time != pub:
                    out["problems"].append(f"{channel.topic}: header differs from the sample's bytes")
            elif schema.encoding == "jsonschema":
                value = json.loads(message.data)
                if schema.name.startswith("foxglove."):
                    v = validators.get(schema.name)
                    if v is None:
                        v = validators[schema.name] = jsonschema.Draft7Validator(json.loads(schema.data))
                    errors = list(v.iter_errors(value))
                    if errors and len(out["problems"]) < 20:
                        out["problems"].append(f"{channel.topic}: {errors[0].message}")
                if channel.topic == "/covey/metrics":
                    # As text: Python reads the JSON numbers exactly; a reader of this output
                    # should not have to (serde_json's default parse can be one ulp off).
                    out["metrics"].append({k: repr(x) if isinstance(x, float) else x for k, x in value.items()})
                if channel.topic == "/covey/log":
                    out["logs"].append(value["message"])
                if channel.topic == "/covey/recorder":
                    out["recorder"] = value
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
