#!/usr/bin/env python3
"""Watch a running cpt stack from Python, over iceoryx2 (PyPI `iceoryx2==0.10.0`).

Subscribes to `cpt/status` (the executive's status, once per sample) and
prints one line per message: mission time, behavior, detections, every
declaration. The domain's iceoryx2 configuration comes from
`cpt ipc-config` (run as the stack's user: the prefix holds its salt).

    cpt ipc-config --domain run-1234 --out /tmp/cpt-iox2.toml
    python3 scripts/cpt_status.py --config /tmp/cpt-iox2.toml [--count N]

The message type is `cpt_wire.StatusMsg`, generated from the Rust type by
`cpt python-types` (`python3 scripts/cpt_wire.py` prints its ctypes layout).
"""

import argparse
import os
import sys
import time

# The wire types, generated from the Rust ones (`cpt python-types`).
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cpt_wire import BEHAVIOR, MAX_SOURCES, SERVICES, StatusMsg  # noqa: E402

BEHAVIORS = [BEHAVIOR[code] for code in sorted(BEHAVIOR)]


def describe(s: StatusMsg) -> str:
    behavior = BEHAVIOR.get(s.behavior, f"code {s.behavior}")
    line = f"t {s.header.t_ns / 1e9:8.1f} s  {behavior:<11} detections {s.detections:5}"
    if s.declared:
        line += f"  declared ({s.declared_x_m:.1f}, {s.declared_y_m:.1f}) m"
    # Every declaration after the first (StatusMsg.v3's decl_* arrays).
    for i in range(1, min(s.n_declared, MAX_SOURCES)):
        x, y = s.decl_xy_m[i]
        line += f"  declared #{i + 1} ({x:.1f}, {y:.1f}) m"
    if s.map_valid:
        line += f"  map mean ({s.map_mean_x_m:.1f}, {s.map_mean_y_m:.1f}) m, region {s.map_region_m2:.0f} m2"
    return line


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", help="the domain's iceoryx2.toml (cpt ipc-config --out FILE)")
    ap.add_argument("--count", type=int, default=0, help="stop after this many messages (0: never)")
    ap.add_argument("--until", choices=BEHAVIORS, help="stop at the first message in this behavior")
    ap.add_argument("--timeout", type=float, default=0.0, help="give up after this many seconds")
    a = ap.parse_args()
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
                .publish_subscribe(SERVICES["cpt/status"])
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
        behavior = BEHAVIOR.get(s.behavior)
        if (a.count and seen >= a.count) or (a.until and behavior == a.until):
            return 0


if __name__ == "__main__":
    sys.exit(main())
