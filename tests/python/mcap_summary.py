#!/usr/bin/env python3
"""Reads a ringleader recording with the MCAP project's own reader and prints, as JSON, what the
end-to-end test checks: channels (topic, schema name and encoding, message encoding, count from
the summary section), per-topic counts and checks over every message (decodes as JSON, numbers
finite, log times in order), plant/state and /scene messages at every `--every-ns` of log time,
and the /faults, /latency and /summary messages in full.

usage: mcap_summary.py RECORDING [--every-ns N]
"""

import argparse
import json
import math
import sys

from mcap.reader import make_reader


def finite_numbers(value):
    """True when every number anywhere in a decoded JSON value is finite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(finite_numbers(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_numbers(v) for v in value)
    return True


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("recording")
    parser.add_argument("--every-ns", type=int, default=100_000_000)
    args = parser.parse_args()

    out = {"channels": [], "topics": {}, "plant_state": [], "scene": [], "events": {}}
    with open(args.recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            print(json.dumps({"error": "no summary section"}))
            return 1
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, ch in sorted(summary.channels.items()):
            schema = summary.schemas.get(ch.schema_id)
            out["channels"].append(
                {
                    "topic": ch.topic,
                    "schema": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "schema_title": json.loads(schema.data).get("title") if schema else None,
                    "message_encoding": ch.message_encoding,
                    "count": counts.get(cid, 0),
                }
            )
        out["message_count"] = summary.statistics.message_count if summary.statistics else None
        out["attachments"] = [a.name for a in reader.iter_attachments()]
        out["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}

        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = channel.topic
            t = out["topics"].setdefault(
                topic,
                {"messages": 0, "json": 0, "finite": 0, "first_ns": None, "last_ns": None},
            )
            t["messages"] += 1
            if t["first_ns"] is None:
                t["first_ns"] = message.log_time
            t["last_ns"] = message.log_time
            try:
                value = json.loads(message.data)
            except ValueError:
                continue
            t["json"] += 1
            if finite_numbers(value):
                t["finite"] += 1
            on_grid = message.log_time % args.every_ns == 0
            if topic == "/plant/state" and on_grid:
                out["plant_state"].append(value)
            elif topic == "/scene" and on_grid:
                out["scene"].append({"log_time": message.log_time, "message": value})
            elif topic in ("/faults", "/latency", "/summary"):
                out["events"].setdefault(topic, []).append(
                    {"log_time": message.log_time, "message": value}
                )
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
