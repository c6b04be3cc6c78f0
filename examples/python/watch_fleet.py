#!/usr/bin/env python3
"""Watch a running ringleader fleet: one line per `plant/state` message, with every robot's
position in cm.

    .venv/bin/python examples/python/watch_fleet.py --run runs/<name>-<time> --count 10

Exit status: 0 after COUNT messages or at the end of the run, 1 on any error (no run, no fleet,
types that do not match), 130 on Ctrl-C. The wire types are described in docs/wire-types.md ("Wire
types"); the classes below mirror common/src/messages.rs byte for byte.
"""

import argparse
import ctypes
import sys
import time
from pathlib import Path

import iceoryx2 as iox2


class RobotState(ctypes.Structure):
    """One robot's true state; `plant/state` carries a slice of these, index = robot id."""

    _fields_ = [
        ("q", ctypes.c_double * 2),  # position, cm
        ("v", ctypes.c_double * 2),  # velocity, cm/s
        ("u", ctypes.c_double * 2),  # input applied over the next tick, cm/s²
        ("status", ctypes.c_uint32),  # bits: 1 waiting, 2 braking, 4/8 u/v saturated, 16 down
        ("robot", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "RobotState"  # the Rust #[type_name]: iceoryx2 matches it, with size and alignment


class PlantStateHeader(ctypes.Structure):
    """User header of `plant/state`."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("t", ctypes.c_double),  # simulated seconds
        ("stamp_ns", ctypes.c_uint64),  # CLOCK_MONOTONIC at publication
        ("robots", ctypes.c_uint32),
        ("finished", ctypes.c_uint32),  # 1 on the last state of the run
    ]

    @staticmethod
    def type_name():
        return "PlantStateHeader"


assert ctypes.sizeof(RobotState) == 56 and ctypes.sizeof(PlantStateHeader) == 32


class Failure(Exception):
    pass


def open_with_retry(what, open_fn, deadline):
    """Opens a service of the fleet, retrying while it does not exist yet (the fleet starting)."""
    while True:
        try:
            return open_fn()
        except (iox2.PublishSubscribeOpenError, iox2.EventOpenError) as e:
            reason = e.args[0] if e.args else repr(e)
            if reason == "IncompatibleTypes":
                reason += " (the fleet's wire types differ from this script's: docs/wire-types.md)"
            if reason != "DoesNotExist":
                raise Failure(f"cannot open {what}: {reason}")
            if time.monotonic() > deadline:
                raise Failure(f"{what} not found: is the fleet of this run going?")
            time.sleep(0.1)


def line(header, states):
    robots = "  ".join(
        f"{'leader' if i == 0 else f'f{i}'} ({s.q[0]:.2f}, {s.q[1]:.2f})"
        for i, s in enumerate(states)
    )
    return f"tick {header.tick}  t {header.t:.3f} s  {robots}"


def watch(run, count, timeout):
    config_file = run / "config" / "iceoryx2.toml"
    if not config_file.is_file():
        raise Failure(f"{config_file} does not exist: --run must be a run folder of ringleader")
    try:
        config = iox2.config.from_file(iox2.FilePath.new(str(config_file)))
    except iox2.ConfigCreationError as e:
        raise Failure(f"{config_file}: {e.args[0] if e.args else e}")

    # The fleet's prefix and root make its services visible; the node would create the root, so
    # wait until the station has made it (it removes it at the end of the run).
    root = Path(config.global_cfg.root_path.to_string())
    deadline = time.monotonic() + timeout
    while not root.is_dir():
        if time.monotonic() > deadline:
            raise Failure(f"the run is not going: its iceoryx2 root {root} does not exist")
        time.sleep(0.1)

    node = (iox2.NodeBuilder.new().config(config).name(iox2.NodeName.new("watch_fleet"))
            .create(iox2.ServiceType.Ipc))
    name = iox2.ServiceName.new("plant/state")
    # Open, never create: the plant creates the services with the limits of the run.
    state = open_with_retry("plant/state", lambda: node.service_builder(name)
                            .publish_subscribe(iox2.Slice[RobotState])
                            .user_header(PlantStateHeader).open(), deadline)
    event = open_with_retry("the plant/state event", lambda: node.service_builder(name)
                            .event().open(), deadline)
    try:
        subscriber = state.subscriber_builder().create()
        listener = event.listener_builder().create()
    except (iox2.SubscriberCreateError, iox2.ListenerCreateError) as e:
        raise Failure(f"cannot attach to plant/state: {e.args[0] if e.args else e} "
                      "(every service admits 8 observers)")
    waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
    _guard = waitset.attach_notification(listener)

    printed = 0
    while count == 0 or printed < count:
        # Sleep until the plant notifies (after each publish), Ctrl-C, or the timeout.
        fired, result = waitset.wait_and_process_with_timeout(iox2.Duration.from_secs_f64(timeout))
        if result in (iox2.WaitSetRunResult.Interrupt, iox2.WaitSetRunResult.TerminationRequest):
            raise KeyboardInterrupt
        if not fired:
            raise Failure(f"no plant/state message for {timeout} s: has the run ended?")
        listener.try_wait()  # consume the wake-ups, or the WaitSet fires again at once
        while (sample := subscriber.receive()) is not None:
            header = sample.user_header().contents
            n = sample.header.number_of_elements
            if n != header.robots:
                raise Failure(f"tick {header.tick}: {n} states for {header.robots} robots")
            payload = sample.payload()
            print(line(header, [payload[i] for i in range(n)]), flush=True)
            printed += 1
            if header.finished:
                print(f"the run has finished (t = {header.t:.3f} s)", file=sys.stderr)
                return
            if printed == count:
                return


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, type=Path, help="the run folder (RUN_DIR)")
    p.add_argument("--count", type=int, default=0,
                   help="exit after N messages (default 0: until the run ends or Ctrl-C)")
    p.add_argument("--timeout", type=float, default=10.0,
                   help="seconds to wait for the fleet, and then for each message (default 10)")
    args = p.parse_args()
    if args.count < 0 or args.timeout <= 0:
        p.error("--count must be >= 0 and --timeout > 0")
    iox2.set_log_level(iox2.LogLevel.Error)
    try:
        watch(args.run, args.count, args.timeout)
    except Failure as e:
        print(f"watch_fleet: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    return 0  # the iceoryx2 objects were released when watch() returned


if __name__ == "__main__":
    sys.exit(main())
