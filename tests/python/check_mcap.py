"""Reads pushgrasp MCAP files the way a user's own tooling would: the `mcap`
reader, `cbor2` for CBOR messages, `json` for JSON messages, and `jsonschema`
against the schema embedded in the file. No mapping of our own.

    check_mcap.py logs FILE...        every CBOR/JSON message validates, and every
                                      message logged by reference (a
                                      pushgrasp.MessageRef) is among the other
                                      files of its run directory: length, CRC-32
                                      and header as the reference says
    check_mcap.py export VIEW.mcap N  the export: JSON only, every message
                                      validates, the expected channels exist

Prints one summary line per file; exits 1 with the failures otherwise.
"""

import base64
import json
import os
import sys
import zlib

import cbor2
import jsonschema
from mcap.reader import make_reader


def read(path):
    """Every message as (schema, channel, decoded value)."""
    validators = {}
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == "cbor":
                value = cbor2.loads(message.data)
            elif channel.message_encoding == "json":
                value = json.loads(message.data)
            else:
                raise SystemExit(f"{path}: {channel.topic}: unexpected encoding {channel.message_encoding}")
            out.append((schema, channel, message, value))
            if schema is not None and schema.id not in validators:
                if schema.encoding != "jsonschema":
                    raise SystemExit(f"{path}: schema {schema.name} has encoding {schema.encoding}")
                validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
    return out, validators


def check_valid(path, messages, validators):
    failures = []
    for schema, channel, _message, value in messages:
        if schema is None:
            failures.append(f"{channel.topic}: no schema")
            continue
        errors = list(validators[schema.id].iter_errors(value))
        if errors:
            failures.append(f"{channel.topic} ({schema.name}): {errors[0].message[:200]} at {list(errors[0].absolute_path)}")
    return failures


def base64_fields(schema, value, failures, where):
    """Fields declared contentEncoding base64 must decode as base64."""
    if isinstance(schema, dict):
        if schema.get("contentEncoding") == "base64" and isinstance(value, str):
            try:
                base64.b64decode(value, validate=True)
            except Exception as e:  # noqa: BLE001 - report any decoding failure
                failures.append(f"{where}: not base64: {e}")
        props = schema.get("properties", {})
        if isinstance(value, dict):
            for k, sub in props.items():
                if k in value:
                    base64_fields(sub, value[k], failures, f"{where}.{k}")
        items = schema.get("items")
        if isinstance(items, dict) and isinstance(value, list):
            for i, v in enumerate(value):
                base64_fields(items, v, failures, f"{where}[{i}]")


def check_references(runs):
    """A reference names a message another file of its run holds in full: the bytes
    of that length and CRC-32, whose decoded header is the reference's header."""
    failures = []
    for run, files in sorted(runs.items()):
        full = {}
        for _path, messages in files:
            for schema, _channel, message, value in messages:
                if schema is not None and schema.name != "pushgrasp.MessageRef":
                    key = (len(message.data), zlib.crc32(message.data))
                    full.setdefault(key, []).append(value)
        resolved = 0
        for path, messages in files:
            for schema, channel, _message, value in messages:
                if schema is None or schema.name != "pushgrasp.MessageRef":
                    continue
                reference = value["reference"]
                candidates = full.get((reference["length"], reference["crc32"]), [])
                if any(c.get("header") == value["header"] for c in candidates):
                    resolved += 1
                else:
                    failures.append(f"{path}: {channel.topic}: no file of {run} holds the "
                                    f"{value['header']['schema']} it refers to")
        print(f"{run}: {resolved} references resolved")
    return failures


def check_logs(paths):
    failures = []
    runs = {}
    for path in paths:
        messages, validators = read(path)
        bad = check_valid(path, messages, validators)
        failures += [f"{path}: {b}" for b in bad]
        print(f"{path}: {len(messages)} messages, {len(messages) - len(bad)} valid")
        runs.setdefault(os.path.dirname(os.path.abspath(path)), []).append((path, messages))
    return failures + check_references(runs)


def check_export(path, perturbations):
    messages, validators = read(path)
    failures = check_valid(path, messages, validators)
    by_topic = {}
    for schema, channel, message, value in messages:
        if channel.message_encoding != "json":
            failures.append(f"{channel.topic}: encoding {channel.message_encoding}, not json")
        by_topic.setdefault(channel.topic, []).append((schema, message, value))
        base64_fields(json.loads(schema.data), value, failures, channel.topic)
    for topic in ["/scene", "/plot/q_star", "/plot/gstar", "/plot/progress", "/result/grasps",
                  "/aggregate/in/eval_result", "/plan/out/plan_request"]:
        if topic not in by_topic:
            failures.append(f"missing channel {topic}; have {sorted(by_topic)}")
    if "/plan/viz" in by_topic:
        failures.append("/plan/viz (polygon units as metres) should be replaced by /scene")
    q_star = by_topic.get("/plot/q_star", [])
    if len(q_star) != perturbations:
        failures.append(f"/plot/q_star has {len(q_star)} messages, expected {perturbations}")
    if [v["n"] for _, _, v in q_star] != list(range(1, len(q_star) + 1)):
        failures.append("/plot/q_star is not n = 1..N in order")
    times = [m.log_time for _, m, _ in q_star]
    if times != sorted(times):
        failures.append("/plot/q_star log times decrease")
    grasps = by_topic.get("/result/grasps", [])
    if len(grasps) == 1:
        result = grasps[0][2]
        if result["q_star"] != max(g["q"] for g in result["grasps"]):
            failures.append("/result/grasps: q_star is not the largest q")
        if q_star and q_star[-1][2]["q_star"] != result["q_star"]:
            failures.append("the last Q*(n) is not the final Q*")
    else:
        failures.append(f"/result/grasps has {len(grasps)} messages")
    # The scene is in metres: the built-in parts are a few hundred units
    # across, so at 1 unit = 1 mm (or a --scale) the part is under a metre.
    scenes = by_topic.get("/scene", [])
    if scenes:
        part = next(e for e in scenes[-1][2]["entities"] if e["id"] == "pushgrasp/part")
        xs = [p["x"] for p in part["lines"][0]["points"]]
        width = max(xs) - min(xs)
        if not 0.0 < width < 2.0:
            failures.append(f"/scene part is {width} m wide")
        print(f"{path}: scene part width {width:.4f} m")
    # Full results are in the workers' logs (the aggregator's refer to them, protocol 4).
    eval_results = [entry for topic, entries in sorted(by_topic.items())
                    if topic.startswith("/worker-") and topic.endswith("/out/eval_result")
                    for entry in entries]
    if not eval_results:
        failures.append(f"no worker's evaluation results; have {sorted(by_topic)}")
    elif not isinstance(eval_results[0][2]["body"]["verdicts"], str):
        failures.append("verdicts are not a base64 string in JSON")
    print(f"{path}: {len(messages)} messages on {len(by_topic)} channels")
    return failures


def main():
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    if sys.argv[1] == "logs":
        failures = check_logs(sys.argv[2:])
    elif sys.argv[1] == "export":
        failures = check_export(sys.argv[2], int(sys.argv[3]))
    else:
        raise SystemExit(__doc__)
    for f in failures[:40]:
        print("FAIL", f)
    if failures:
        print(f"{len(failures)} failures")
        sys.exit(1)


if __name__ == "__main__":
    main()
