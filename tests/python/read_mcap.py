#!/usr/bin/env python3
"""Reads a ReGen episode MCAP with the official `mcap` Python reader and prints a JSON summary.

Usage: read_mcap.py FILE [--actions]

With --actions the summary also lists every step's action (translation, rotation, gripper), in
step order.

Every message is decoded as JSON; images are checked (rgb8, step == width*3, base64 data of
width*height*3 bytes). Exit status 2 when the `mcap` package (or `lz4`, needed for lz4 chunks)
is missing, 1 when the file is not a consistent episode.
"""

import base64
import json
import sys

try:
    import lz4.frame  # noqa: F401  (mcap needs it for lz4 chunks)
    from mcap.reader import NonSeekingReader, make_reader
except ImportError as exc:  # pragma: no cover - the message is the point
    print(
        f"python mcap reader not importable ({exc}); run: "
        "python3 -m venv .venv && .venv/bin/pip install mcap lz4",
        file=sys.stderr,
    )
    sys.exit(2)

IMAGE_TOPICS = ("/camera/agentview", "/camera/wrist")


def fail(msg):
    print(f"read_mcap.py: {msg}", file=sys.stderr)
    sys.exit(1)


def main(path, with_actions=False):
    topics = {}
    meta = None
    image_sizes = {}
    actions = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            body = json.loads(message.data)
            entry = topics.setdefault(
                channel.topic,
                {
                    "schema": schema.name if schema else "",
                    "schema_encoding": schema.encoding if schema else "",
                    "message_encoding": channel.message_encoding,
                    "count": 0,
                    "sequences": [],
                },
            )
            entry["count"] += 1
            entry["sequences"].append(message.sequence)
            if schema is not None and schema.encoding == "jsonschema":
                json.loads(schema.data)  # the schema itself must be JSON
            if channel.topic == "/episode/meta":
                meta = body
            if channel.topic == "/action":
                actions[body["step_index"]] = body["translation"] + body["rotation_axis_angle"] + [body["gripper"]]
            if channel.topic in IMAGE_TOPICS:
                w, h = body["width"], body["height"]
                if body["encoding"] != "rgb8":
                    fail(f"{channel.topic}: encoding {body['encoding']}")
                if body["step"] != w * 3:
                    fail(f"{channel.topic}: step {body['step']} for width {w}")
                data = base64.b64decode(body["data"], validate=True)
                if len(data) != w * h * 3:
                    fail(f"{channel.topic}: {len(data)} bytes for {w}x{h}")
                image_sizes.setdefault(channel.topic, set()).add((w, h))
    # The streaming reader, with chunk and data-section CRCs checked, sees the same messages.
    with open(path, "rb") as f:
        streamed = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
    if streamed != sum(e["count"] for e in topics.values()):
        fail(f"streaming reader saw {streamed} messages")
    if meta is None:
        fail("no /episode/meta message")
    n = meta["num_steps"]
    for topic in IMAGE_TOPICS + ("/proprio", "/action"):
        got = topics.get(topic, {}).get("count", 0)
        if got != n:
            fail(f"{topic}: {got} messages for {n} steps")
        if sorted(topics[topic]["sequences"]) != list(range(n)):
            fail(f"{topic}: sequences are not 0..{n}")
    chunk_compression = sorted({c.compression for c in summary.chunk_indexes}) if summary else []
    out = {
        "library": header.library,
        "num_steps": n,
        "meta": meta["meta"],
        "has_init_state": meta["init_state"] is not None,
        "chunk_compression": chunk_compression,
        "statistics_message_count": summary.statistics.message_count if summary and summary.statistics else None,
        "topics": {t: {k: v for k, v in e.items() if k != "sequences"} for t, e in topics.items()},
        "image_sizes": {t: sorted(list(s)) for t, s in image_sizes.items()},
    }
    if with_actions:
        out["actions"] = [actions[i] for i in sorted(actions)]
    print(json.dumps(out, sort_keys=True))


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) not in (1, 2) or (len(args) == 2 and args[1] != "--actions"):
        print("usage: read_mcap.py FILE [--actions]", file=sys.stderr)
        sys.exit(64)
    main(args[0], len(args) == 2)
