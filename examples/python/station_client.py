#!/usr/bin/env python3
"""A pushgrasp station client over iceoryx2 (the PyPI package `iceoryx2`, 0.10).

Sends one plan request to a running `pushgrasp station --name NAME` on this host and
prints the answer as JSON: the `plan --json` document with the answer's `station` block.

    python station_client.py --station NAME --polygon part.json --seed 3 [--rho 2]
    python station_client.py --station NAME --builtin plug --param perturbations=50

The wire format (README, "Station wire format"): iceoryx2 domain prefix `pg_st-NAME_`,
root directory `/tmp/pushgrasp-<uid>/`, request-response service
`pushgrasp/station/NAME/plan` with `[u8]` slices as request and response payloads (user
headers `()`); one CBOR request document in, one CBOR response document out.
Needs: iceoryx2 (0.10.x) and cbor2.
"""

import argparse
import ctypes
import json
import os
import sys
import time

import cbor2
import iceoryx2 as iox2


def station_config(name):
    """The iceoryx2 config of station `name`: its prefix and the per-user root."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"pg_st-{name}_")
    config.global_cfg.root_path = iox2.Path.new(f"/tmp/pushgrasp-{os.geteuid()}/")
    return config


def call(name, request, timeout_s=600.0):
    """Sends one request document (a dict) and returns the decoded answer (a dict)."""
    iox2.set_log_level(iox2.LogLevel.Error)
    node = (
        iox2.NodeBuilder.new()
        .config(station_config(name))
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )
    service = (
        node.service_builder(iox2.ServiceName.new(f"pushgrasp/station/{name}/plan"))
        .request_response(
            iox2.Slice[ctypes.c_uint8], iox2.Slice[ctypes.c_uint8]
        )
        .open()
    )
    payload = cbor2.dumps(request)
    client = (
        service.client_builder()
        .initial_max_slice_len(len(payload))
        .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
        .create()
    )
    uninit = client.loan_slice_uninit(len(payload))
    target = (ctypes.c_uint8 * len(payload)).from_address(uninit.payload_ptr)
    ctypes.memmove(target, payload, len(payload))
    pending = uninit.assume_init().send()
    start = time.monotonic()
    while True:
        response = pending.receive()
        if response is not None:
            answer = bytes(response.payload().as_memory_view())
            response.delete()
            pending.delete()
            return cbor2.loads(answer)
        if time.monotonic() - start > timeout_s:
            raise TimeoutError(f"station {name} did not answer within {timeout_s} s")
        time.sleep(0.0005)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--station", default="default")
    part = parser.add_mutually_exclusive_group()
    part.add_argument("--polygon", help="a shape file (JSON)")
    part.add_argument("--builtin", help="a built-in part")
    part.add_argument("--image", help="a photo (PNG or JPEG)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--rho", type=float)
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        help="NAME=VALUE, any plan parameter (e.g. perturbations=50, stop=window)",
    )
    parser.add_argument("--deadline-ms", type=int)
    parser.add_argument("--request-id", default="")
    args = parser.parse_args()

    request = {"type": "plan", "request_id": args.request_id, "params": {}}
    if args.polygon:
        with open(args.polygon, encoding="utf-8") as f:
            request["shape"] = json.load(f)
    elif args.builtin:
        request["builtin"] = args.builtin
    elif args.image:
        with open(args.image, "rb") as f:
            request["image"] = {"bytes": f.read()}
    if args.seed is not None:
        request["params"]["seed"] = args.seed
    if args.rho is not None:
        request["params"]["rho"] = args.rho
    for item in args.param:
        key, _, value = item.partition("=")
        try:
            request["params"][key] = json.loads(value)
        except json.JSONDecodeError:
            request["params"][key] = value
    if args.deadline_ms is not None:
        request["deadline_ms"] = args.deadline_ms

    answer = call(args.station, request)
    if answer.get("type") == "planned":
        document = dict(answer["result"])
        document["station"] = answer["station"]
        print(json.dumps(document))
        return 0
    print(f"error: {answer.get('message', answer)}", file=sys.stderr)
    return int(answer.get("code", 1))


if __name__ == "__main__":
    sys.exit(main())
