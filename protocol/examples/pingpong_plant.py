"""The plant role of pingpong.rs, in Python with the `iceoryx2` 0.10.0 package from PyPI.

It proves the cross-language rules of PROTOCOL.md: ctypes structures written from the layout
tables, the explicit type names, the `()` user header, the shared service settings, and the
handshake. Run it against the Rust controller role:

    Terminal 1:  python3 protocol/examples/pingpong_plant.py --loop demo --ticks 1000
    Terminal 2:  cargo run -p fuzzloop-protocol --example pingpong -- controller --loop demo

Both take `--prefix P --root DIR` to isolate the loop (iceoryx2's global prefix and root path).
"""

import argparse
import ctypes
import os
import random
import sys
import time

import iceoryx2 as iox2

PROTOCOL_VERSION = 2
NO_SEQ = NO_TICK = (1 << 64) - 1
APPLIED_NONE = 0
MAX_OUTPUTS, MAX_INPUTS, MAX_STATES = 8, 8, 32
PERIOD_NS = 1_000_000
OUTPUT_FLAG_LAST = 1 << 2
EVENT_SAMPLE_PUBLISHED = 1


class PlantOutput(ctypes.Structure):
    """PROTOCOL.md, PlantOutput: 200 bytes, alignment 8 (protocol version 2)."""

    _fields_ = [
        ("run_id", ctypes.c_uint64),
        ("seq", ctypes.c_uint64),
        ("t_plant_s", ctypes.c_double),
        ("t_pub_ns", ctypes.c_uint64),
        ("deadline_ns", ctypes.c_uint64),
        ("n_outputs", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("y", ctypes.c_double * MAX_OUTPUTS),
        ("applied_seq", ctypes.c_uint64),
        ("episode_start", ctypes.c_uint64),
        ("n_inputs", ctypes.c_uint32),
        ("applied_kind", ctypes.c_uint32),
        ("applied_v", ctypes.c_double * MAX_INPUTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/PlantOutput2"


class Command(ctypes.Structure):
    """PROTOCOL.md, Command: 112 bytes, alignment 8."""

    _fields_ = [
        ("run_id", ctypes.c_uint64),
        ("seq", ctypes.c_uint64),
        ("t_recv_ns", ctypes.c_uint64),
        ("t_pub_ns", ctypes.c_uint64),
        ("compute_ns", ctypes.c_uint64),
        ("n_inputs", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("v", ctypes.c_double * MAX_INPUTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/Command"


class PlantDescriptor(ctypes.Structure):
    """PROTOCOL.md, PlantDescriptor: 400 bytes, alignment 8."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("run_id", ctypes.c_uint64),
        ("period_ns", ctypes.c_uint64),
        ("command_budget_ns", ctypes.c_uint64),
        ("n_outputs", ctypes.c_uint32),
        ("n_inputs", ctypes.c_uint32),
        ("n_states", ctypes.c_uint32),
        ("watchdog_ticks", ctypes.c_uint32),
        ("state_orders", ctypes.c_uint32 * MAX_OUTPUTS),
        ("plant_name", ctypes.c_uint8 * 32),
        ("signal_names", (ctypes.c_uint8 * 16) * (MAX_OUTPUTS + MAX_INPUTS)),
        ("reserved", ctypes.c_uint32 * 8),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/PlantDescriptor"


class ControllerHello(ctypes.Structure):
    """PROTOCOL.md, ControllerHello: 64 bytes, alignment 8."""

    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("run_id", ctypes.c_uint64),
        ("controller_id", ctypes.c_uint64),
        ("period_ns", ctypes.c_uint64),
        ("n_outputs", ctypes.c_uint32),
        ("n_inputs", ctypes.c_uint32),
        ("mismatch", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32 * 4),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/ControllerHello"


assert ctypes.sizeof(PlantOutput) == 200 and ctypes.alignment(PlantOutput) == 8
assert ctypes.sizeof(Command) == 112 and ctypes.alignment(Command) == 8
assert ctypes.sizeof(PlantDescriptor) == 400 and ctypes.alignment(PlantDescriptor) == 8
assert ctypes.sizeof(ControllerHello) == 64 and ctypes.alignment(ControllerHello) == 8


def pubsub(node, name, payload, history, buffer):
    """open_or_create with the settings of PROTOCOL.md (all pub-sub services: 1 publisher,
    4 subscribers, 8 nodes, safe overflow)."""
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .publish_subscribe(payload)
        .history_size(history)
        .subscriber_max_buffer_size(buffer)
        .max_publishers(1)
        .max_subscribers(4)
        .max_nodes(8)
        .enable_safe_overflow(True)
        .open_or_create()
    )


def event(node, name):
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_notifiers(1)
        .max_listeners(4)
        .max_nodes(8)
        .event_id_max_value(255)
        .open_or_create()
    )


def name_field(size, text):
    raw = text.encode()
    assert len(raw) <= size
    return (ctypes.c_uint8 * size)(*raw)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--loop", default="demo")
    ap.add_argument("--ticks", type=int, default=1000)
    ap.add_argument("--prefix")
    ap.add_argument("--root")
    a = ap.parse_args()

    # This OS user's own iceoryx2 domain unless told otherwise (PROTOCOL.md section 2).
    uid = os.geteuid()
    prefix = a.prefix or f"fuzzloop_u{uid}_"
    cfg = iox2.config.default()
    cfg.global_cfg.prefix = iox2.FileName.new(prefix)
    cfg.global_cfg.root_path = iox2.Path.new(a.root or f"/tmp/fuzzloop-{uid}/")
    node = (
        iox2.NodeBuilder.new()
        .name(iox2.NodeName.new("pingpong-plant-py"))
        .config(cfg)
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )
    # iceoryx2 creates the domain's node counter 0666: make ours 0600 (PROTOCOL.md section 2).
    for n in os.listdir("/dev/shm"):
        f = "/dev/shm/" + n
        if n.startswith(prefix) and n.endswith(".global_mgmt") and os.lstat(f).st_uid == uid:
            os.chmod(f, 0o600)
    base = f"fuzzloop/{a.loop}/"

    desc_pub = pubsub(node, base + "descriptor", PlantDescriptor, 1, 2).publisher_builder().create()
    hello_sub = pubsub(node, base + "hello", ControllerHello, 1, 2).subscriber_builder().create()

    run_id = random.getrandbits(64)
    d = PlantDescriptor(
        protocol_version=PROTOCOL_VERSION,
        run_id=run_id,
        period_ns=PERIOD_NS,
        command_budget_ns=PERIOD_NS // 2,
        n_outputs=1,
        n_inputs=1,
        watchdog_ticks=10,
        plant_name=name_field(32, "pingpong-py"),
    )
    d.signal_names[0] = name_field(16, "y1")
    d.signal_names[MAX_OUTPUTS] = name_field(16, "v1")
    desc_pub.send_copy(d)
    print(f"plant.py: run {run_id:#018x}: descriptor published, waiting for a controller")

    last_resend = time.monotonic_ns()
    while True:
        s = hello_sub.receive()
        if s is not None:
            h = s.payload().contents
            if h.run_id == run_id and h.status == 0 and h.mismatch == 0:
                print(f"plant.py: accepted by controller {h.controller_id:#018x}")
                break
            if h.run_id == run_id:
                print(f"plant.py: refused, mismatch bits {h.mismatch:#x}", file=sys.stderr)
                return 1
        # History reaches a late subscriber only when the publisher updates its connections.
        desc_pub.update_connections()
        if time.monotonic_ns() - last_resend > 100_000_000:
            desc_pub.send_copy(d)
            last_resend = time.monotonic_ns()
        time.sleep(0.001)

    out_svc = pubsub(node, base + "plant-output", PlantOutput, 0, 4)
    out_pub = out_svc.publisher_builder().create()
    cmd_sub = pubsub(node, base + "command", Command, 0, 4).subscriber_builder().create()
    notifier = (
        event(node, base + "plant-output-event")
        .notifier_builder()
        .default_event_id(iox2.EventId.new(EVENT_SAMPLE_PUBLISHED))
        .create()
    )
    listener = event(node, base + "command-event").listener_builder().create()
    while out_svc.dynamic_config.number_of_subscribers == 0:
        time.sleep(0.001)

    start = time.monotonic_ns()  # CLOCK_MONOTONIC on Linux
    answered = 0
    for k in range(a.ticks):
        deadline_ns = start + k * PERIOD_NS
        y = PlantOutput(
            run_id=run_id,
            seq=k,
            t_plant_s=k * PERIOD_NS * 1e-9,
            t_pub_ns=max(time.monotonic_ns(), deadline_ns),
            deadline_ns=deadline_ns,
            n_outputs=1,
            flags=OUTPUT_FLAG_LAST if k + 1 == a.ticks else 0,
            # It integrates nothing: no command applied (v = 0, kind none), one episode from 0.
            applied_seq=NO_SEQ,
            episode_start=NO_TICK if k == 0 else 0,
            n_inputs=1,
            applied_kind=APPLIED_NONE,
        )
        y.y[0] = float(k)
        out_pub.loan_uninit().write_payload(y).send()
        notifier.notify()
        while True:
            listener.timed_wait(iox2.Duration.from_secs(1))
            s = cmd_sub.receive()
            found = False
            while s is not None:
                c = s.payload().contents
                if c.run_id == run_id and c.seq == k and c.v[0] == -float(k):
                    found = True
                s = cmd_sub.receive()
            if found:
                answered += 1
                break
    print(f"plant.py: {answered} of {a.ticks} ticks answered")
    return 0


if __name__ == "__main__":
    sys.exit(main())
