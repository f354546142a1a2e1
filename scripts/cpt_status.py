#!/usr/bin/env python3
"""Watch a running cpt stack from Python, over iceoryx2 (PyPI `iceoryx2==0.10.0`).

Subscribes to `cpt/status` (the executive's status, once per sample) and
prints one line per message: mission time, behavior, detections, the
declaration. The domain's iceoryx2 configuration comes from
`cpt ipc-config` (run as the stack's user: the prefix holds its salt).

    cpt ipc-config --domain run-1234 --out /tmp/cpt-iox2.toml
    python3 scripts/cpt_status.py --config /tmp/cpt-iox2.toml [--count N]

`--layout` prints the ctypes layout as JSON instead (tests/outside.rs checks
it against the Rust wire types, field by field).
"""

import argparse
import ctypes
import json
import sys
import time

# The wire types, as in protocol/src/wire.rs (#[repr(C)]).
STATUS_LIST_HEAD = 3

# cpt_planner::Behavior, by code (protocol/src/codes.rs).
BEHAVIORS = [
    "goto_start",
    "find_plume",
    "track_in",
    "track_out",
    "reacquire",
    "flyby",
    "goto_home",
    "complete",
    "aborted",
]


class Header(ctypes.Structure):
    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("epoch", ctypes.c_uint64),
    ]


class StatusMsg(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("behavior", ctypes.c_uint8),
        ("cage_active", ctypes.c_bool),
        ("outside_m", ctypes.c_double),
        ("detections", ctypes.c_uint64),
        ("declaration_points", ctypes.c_uint32),
        ("list_len", ctypes.c_uint32),
        ("list_head", (ctypes.c_double * 2) * STATUS_LIST_HEAD),
        ("declared", ctypes.c_bool),
        ("declared_x_m", ctypes.c_double),
        ("declared_y_m", ctypes.c_double),
        ("faults", ctypes.c_uint8),
        ("track_outs", ctypes.c_uint32),
        ("reacquires", ctypes.c_uint32),
        ("find_entries", ctypes.c_uint32),
        ("cage_overrides", ctypes.c_uint32),
        ("declared_low_confidence", ctypes.c_bool),
        ("map_valid", ctypes.c_bool),
        ("map_mean_x_m", ctypes.c_double),
        ("map_mean_y_m", ctypes.c_double),
        ("map_peak_x_m", ctypes.c_double),
        ("map_peak_y_m", ctypes.c_double),
        ("map_region_m2", ctypes.c_double),
        ("map_detections", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        # The Rust type's #[type_name]: iceoryx2 refuses a mismatch.
        return "cpt::StatusMsg.v2"


def layout() -> dict:
    return {
        "StatusMsg": {
            "type_name": StatusMsg.type_name(),
            "size": ctypes.sizeof(StatusMsg),
            "align": ctypes.alignment(StatusMsg),
            "fields": {name: getattr(StatusMsg, name).offset for name, _ in StatusMsg._fields_},
        },
        "behaviors": BEHAVIORS,
    }


def describe(s: StatusMsg) -> str:
    behavior = BEHAVIORS[s.behavior] if s.behavior < len(BEHAVIORS) else f"code {s.behavior}"
    line = f"t {s.header.t_ns / 1e9:8.1f} s  {behavior:<11} detections {s.detections:5}"
    if s.declared:
        line += f"  declared ({s.declared_x_m:.1f}, {s.declared_y_m:.1f}) m"
    if s.map_valid:
        line += f"  map mean ({s.map_mean_x_m:.1f}, {s.map_mean_y_m:.1f}) m, region {s.map_region_m2:.0f} m2"
    return line


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="the domain's iceoryx2.toml (cpt ipc-config --out FILE)")
    ap.add_argument("--count", type=int, default=0, help="stop after this many messages (0: never)")
    ap.add_argument("--until", choices=BEHAVIORS, help="stop at the first message in this behavior")
    ap.add_argument("--timeout", type=float, default=0.0, help="give up after this many seconds")
    ap.add_argument("--layout", action="store_true", help="print the ctypes layout as JSON and exit")
    a = ap.parse_args()
    if a.layout:
        print(json.dumps(layout()))
        return 0
    if not a.config:
        ap.error("--config is required (cpt ipc-config --domain NAME --out FILE)")

    import iceoryx2 as iox

    iox.set_log_level(iox.LogLevel.Warn)
    config = iox.config.from_file(iox.FilePath.new(a.config))
    node = iox.NodeBuilder.new().config(config).create(iox.ServiceType.Ipc)
    # Wait for the executive to create its status service.
    start = time.monotonic()
    while True:
        try:
            service = (
                node.service_builder(iox.ServiceName.new("cpt/status"))
                .publish_subscribe(StatusMsg)
                .open()
            )
            break
        except Exception as e:  # not there yet
            if a.timeout and time.monotonic() - start > a.timeout:
                print(f"cpt/status: {e}", file=sys.stderr)
                return 1
            time.sleep(0.05)
    subscriber = service.subscriber_builder().create()
    seen = 0
    while True:
        sample = subscriber.receive()
        if sample is None:
            if a.timeout and time.monotonic() - start > a.timeout:
                print(f"timeout after {seen} messages", file=sys.stderr)
                return 1
            time.sleep(0.005)
            continue
        s = sample.payload().contents
        print(describe(s), flush=True)
        seen += 1
        behavior = BEHAVIORS[s.behavior] if s.behavior < len(BEHAVIORS) else None
        if (a.count and seen >= a.count) or (a.until and behavior == a.until):
            return 0


if __name__ == "__main__":
    sys.exit(main())
