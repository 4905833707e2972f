#!/usr/bin/env python3
"""A fuzzloop plant in Python: Example 1 of Tong & Li, closed over iceoryx2 with controller-daemon.

Everything here comes from protocol/PROTOCOL.md (protocol version 2) and the PyPI package
`iceoryx2==0.10.0`; nothing is imported from the Rust code. The plant:

- opens the handshake services first, announces itself with a PlantDescriptor (with its safe
  rule: zero) and re-publishes it every 100 ms until a controller accepts it (PROTOCOL.md
  section 3, the resend rule), then opens plant-output and waits until the controller's
  subscriber is connected, so that y_0 is not lost;
- reports in every sample what it applied over the tick before (new, held, safe or none, the
  command's seq and v, the episode's first tick: PROTOCOL.md section 7);
- owns the clock: tick k has the deadline t_k = start + k*T on CLOCK_MONOTONIC (drift-free: the
  deadline is computed from k, never accumulated). It sleeps until `--spin-window` before t_k,
  spins to t_k, publishes y_k, waits for the command that echoes k until t_k + the command
  budget, applies it over [t_k, t_{k+1}] through the dead zone (eq. 2), and integrates the model
  with classical RK4 in `--substeps` equal steps, in the same floating-point order as
  plant-daemon, so that a lockstep run equals `fuzzloop sim`;
- with `--lockstep`, waits for every command with no deadline (watchdog off): deterministic;
- publishes the true state on `telemetry` (descriptor flag 1) unless `--no-telemetry`.

Usage (see README.md):

    Terminal 1:  controller-daemon --example 1 --plant-timeout 60s
    Terminal 2:  python3 examples/python-plant/plant.py --duration 20s

To swap in your own plant, replace `Example1` (a model: orders, derivative, output) and
`example1_plant()` (x(0), dead zones) and keep the rest.

Exit codes (fuzzloop's contract): 0 the run finished; 2 bad command line; 3 stopped early (the
handshake was refused or timed out, the controller left in lockstep, a state left the bound);
1 any other failure (iceoryx2 could not be set up, another plant holds the loop).
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import math
import os
import random
import re
import signal
import sys
import time

# --------------------------------------------------------------------------------------------
# The wire format: PROTOCOL.md, section 4. Native byte order, no implicit padding, alignment 8.
# --------------------------------------------------------------------------------------------

PROTOCOL_VERSION = 2
NO_SEQ = NO_TICK = (1 << 64) - 1
APPLIED_NONE, APPLIED_NEW, APPLIED_HELD, APPLIED_SAFE = 0, 1, 2, 3
SAFE_RULE_ZERO = 0
MAX_OUTPUTS, MAX_INPUTS, MAX_STATES = 8, 8, 32
PLANT_NAME_LEN, SIGNAL_NAME_LEN = 32, 16
DESCRIPTOR_RESEND_PERIOD_NS = 100_000_000  # DESCRIPTOR_RESEND_PERIOD_MS = 100
EVENT_SAMPLE_PUBLISHED = 1

DESCRIPTOR_FLAG_TELEMETRY = 1 << 0
DESCRIPTOR_FLAG_LOCKSTEP = 1 << 1
OUTPUT_FLAG_LOCKSTEP = 1 << 0
OUTPUT_FLAG_SAFE_STATE = 1 << 1
OUTPUT_FLAG_LAST = 1 << 2
COMMAND_FLAG_FROZEN = 1 << 0
COMMAND_FLAG_LAST = 1 << 1
COMMAND_FLAGS_KNOWN = COMMAND_FLAG_FROZEN | COMMAND_FLAG_LAST
TELEMETRY_FLAG_HELD = 1 << 0
TELEMETRY_FLAG_SAFE = 1 << 1
HELLO_ACCEPTED, HELLO_REFUSED = 0, 1
MISMATCH_VERSION, MISMATCH_OUTPUTS, MISMATCH_INPUTS = 1, 2, 4
MISMATCH_PERIOD, MISMATCH_INVALID = 8, 16

u32, u64, f64, u8 = ctypes.c_uint32, ctypes.c_uint64, ctypes.c_double, ctypes.c_uint8


class PlantDescriptor(ctypes.Structure):
    """Plant -> controller, service `descriptor`: 400 bytes, alignment 8."""

    _fields_ = [
        ("protocol_version", u32),
        ("flags", u32),
        ("run_id", u64),
        ("period_ns", u64),
        ("command_budget_ns", u64),
        ("n_outputs", u32),
        ("n_inputs", u32),
        ("n_states", u32),
        ("watchdog_ticks", u32),
        ("state_orders", u32 * MAX_OUTPUTS),
        ("plant_name", u8 * PLANT_NAME_LEN),
        ("signal_names", (u8 * SIGNAL_NAME_LEN) * (MAX_OUTPUTS + MAX_INPUTS)),
        ("safe_rule", u32),
        ("safe_ramp_ticks", u32),
        ("reserved", u32 * 6),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/PlantDescriptor"


class ControllerHello(ctypes.Structure):
    """Controller -> plant, service `hello`: 64 bytes, alignment 8."""

    _fields_ = [
        ("protocol_version", u32),
        ("status", u32),
        ("run_id", u64),
        ("controller_id", u64),
        ("period_ns", u64),
        ("n_outputs", u32),
        ("n_inputs", u32),
        ("mismatch", u32),
        ("flags", u32),
        ("reserved", u32 * 4),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/ControllerHello"


class PlantOutput(ctypes.Structure):
    """Plant -> controller, service `plant-output`, one per tick: 200 bytes, alignment 8."""

    _fields_ = [
        ("run_id", u64),
        ("seq", u64),
        ("t_plant_s", f64),
        ("t_pub_ns", u64),
        ("deadline_ns", u64),
        ("n_outputs", u32),
        ("flags", u32),
        ("y", f64 * MAX_OUTPUTS),
        ("applied_seq", u64),
        ("episode_start", u64),
        ("n_inputs", u32),
        ("applied_kind", u32),
        ("applied_v", f64 * MAX_INPUTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/PlantOutput2"


class Command(ctypes.Structure):
    """Controller -> plant, service `command`, one per answered sample: 112 bytes, alignment 8."""

    _fields_ = [
        ("run_id", u64),
        ("seq", u64),
        ("t_recv_ns", u64),
        ("t_pub_ns", u64),
        ("compute_ns", u64),
        ("n_inputs", u32),
        ("flags", u32),
        ("v", f64 * MAX_INPUTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/Command"


class Telemetry(ctypes.Structure):
    """Plant -> recorder, service `telemetry`, one per tick (optional): 424 bytes, alignment 8."""

    _fields_ = [
        ("run_id", u64),
        ("seq", u64),
        ("t_plant_s", f64),
        ("n_states", u32),
        ("n_inputs", u32),
        ("flags", u32),
        ("reserved", u32),
        ("x", f64 * MAX_STATES),
        ("v", f64 * MAX_INPUTS),
        ("u", f64 * MAX_INPUTS),
    ]

    @staticmethod
    def type_name() -> str:
        return "fuzzloop/Telemetry"


# The layout tables of PROTOCOL.md, checked against ctypes at start: (field, offset, size).
LAYOUT = {
    PlantDescriptor: (400, [("protocol_version", 0, 4), ("flags", 4, 4), ("run_id", 8, 8),
                            ("period_ns", 16, 8), ("command_budget_ns", 24, 8),
                            ("n_outputs", 32, 4), ("n_inputs", 36, 4), ("n_states", 40, 4),
                            ("watchdog_ticks", 44, 4), ("state_orders", 48, 32),
                            ("plant_name", 80, 32), ("signal_names", 112, 256),
                            ("safe_rule", 368, 4), ("safe_ramp_ticks", 372, 4),
                            ("reserved", 376, 24)]),
    ControllerHello: (64, [("protocol_version", 0, 4), ("status", 4, 4), ("run_id", 8, 8),
                           ("controller_id", 16, 8), ("period_ns", 24, 8), ("n_outputs", 32, 4),
                           ("n_inputs", 36, 4), ("mismatch", 40, 4), ("flags", 44, 4),
                           ("reserved", 48, 16)]),
    PlantOutput: (200, [("run_id", 0, 8), ("seq", 8, 8), ("t_plant_s", 16, 8),
                        ("t_pub_ns", 24, 8), ("deadline_ns", 32, 8), ("n_outputs", 40, 4),
                        ("flags", 44, 4), ("y", 48, 64), ("applied_seq", 112, 8),
                        ("episode_start", 120, 8), ("n_inputs", 128, 4),
                        ("applied_kind", 132, 4), ("applied_v", 136, 64)]),
    Command: (112, [("run_id", 0, 8), ("seq", 8, 8), ("t_recv_ns", 16, 8), ("t_pub_ns", 24, 8),
                    ("compute_ns", 32, 8), ("n_inputs", 40, 4), ("flags", 44, 4),
                    ("v", 48, 64)]),
    Telemetry: (424, [("run_id", 0, 8), ("seq", 8, 8), ("t_plant_s", 16, 8), ("n_states", 24, 4),
                      ("n_inputs", 28, 4), ("flags", 32, 4), ("reserved", 36, 4),
                      ("x", 40, 256), ("v", 296, 64), ("u", 360, 64)]),
}


def check_layouts() -> None:
    """Fails loudly if ctypes lays a struct out differently from PROTOCOL.md."""
    for cls, (size, fields) in LAYOUT.items():
        assert ctypes.sizeof(cls) == size, (cls.__name__, ctypes.sizeof(cls))
        assert ctypes.alignment(cls) == 8, (cls.__name__, ctypes.alignment(cls))
        assert [f[0] for f in cls._fields_] == [f[0] for f in fields], cls.__name__
        for name, offset, fsize in fields:
            d = getattr(cls, name)
            assert (d.offset, d.size) == (offset, fsize), (cls.__name__, name, d.offset, d.size)


def encode_name(text: str, size: int):
    """A NUL-padded UTF-8 name field (PROTOCOL.md section 1)."""
    raw = text.encode("utf-8")
    if len(raw) > size or b"\0" in raw:
        raise ValueError(f"name {text!r} does not fit a {size}-byte field")
    return (u8 * size)(*raw)


# --------------------------------------------------------------------------------------------
# The plant: Example 1 (spec section 6) with its dead zones, integrated like plant-daemon.
# --------------------------------------------------------------------------------------------


class Example1:
    """Tong & Li, Example 1 (n = 2, m = 2), eq. (1):

        x'11 = x11^2/2 + x12 + sin(x11 x12)
        x'12 = x11 x12 + u1 + cos(x11 x12 x22)
        x'21 = -x21 sin^2(x21) + x22 + sin(x22) / (10 + 0.1 cos(x12))
        x'22 = x22 x11 sin(x12) + u2 + sin(x11 x12 x21 x22)

    y1 = x11, y2 = x21. The expressions are written in the same order as plant-daemon's
    (plant-daemon/models/src/models.rs), so that the floating-point results are the same bits.
    """

    name = "example1-py"
    orders = [2, 2]
    signal_names = (["y1", "y2"], ["v1", "v2"])

    @staticmethod
    def derivative(_t: float, x: list, u: list) -> list:
        x11, x12, x21, x22 = x[0], x[1], x[2], x[3]
        s21 = math.sin(x21)
        return [
            0.5 * x11 * x11 + x12 + math.sin(x11 * x12),
            x11 * x12 + u[0] + math.cos(x11 * x12 * x22),
            -x21 * s21 * s21 + x22 + math.sin(x22) / (10.0 + 0.1 * math.cos(x12)),
            x22 * x11 * math.sin(x12) + u[1] + math.sin(x11 * x12 * x21 * x22),
        ]

    @staticmethod
    def output(x: list) -> list:
        return [x[0], x[2]]


class Arm:
    """The worked example of configs/README.md (n = 1, m = 2): a motor-driven arm, angle x1 [rad]
    and angular velocity x2 [rad/s], with gravity, viscous friction and a bounded disturbance:

        x'1 = x2
        x'2 = -4.9 sin(x1) - 0.5 x2 + u + 0.1 sin(x1 x2)

    y = x1. Its controller config is examples/python-plant/arm-controller.toml.
    """

    name = "arm-py"
    orders = [2]
    signal_names = (["angle"], ["torque"])

    @staticmethod
    def derivative(_t: float, x: list, u: list) -> list:
        x1, x2 = x[0], x[1]
        return [x2, -4.9 * math.sin(x1) - 0.5 * x2 + u[0] + 0.1 * math.sin(x1 * x2)]

    @staticmethod
    def output(x: list) -> list:
        return [x[0]]


class DeadZone:
    """Eq. (2): u = m_r (v - b_r) for v >= b_r; 0 for -b_l < v < b_r; m_l (v + b_l) for v <= -b_l."""

    def __init__(self, m_r: float, m_l: float, b_r: float, b_l: float):
        self.m_r, self.m_l, self.b_r, self.b_l = m_r, m_l, b_r, b_l

    def apply(self, v: float) -> float:
        if v >= self.b_r:
            return self.m_r * (v - self.b_r)
        if v <= -self.b_l:
            return self.m_l * (v + self.b_l)
        if v != v:  # NaN passes through
            return v
        return 0.0


def rk4_step(f, t: float, h: float, x: list, u: list) -> list:
    """One classical RK4 step from t to t + h, in plant-daemon's order (plant/rk4.rs)."""
    n = len(x)
    k1 = f(t, x, u)
    tmp = [x[i] + 0.5 * h * k1[i] for i in range(n)]
    k2 = f(t + 0.5 * h, tmp, u)
    tmp = [x[i] + 0.5 * h * k2[i] for i in range(n)]
    k3 = f(t + 0.5 * h, tmp, u)
    tmp = [x[i] + h * k3[i] for i in range(n)]
    k4 = f(t + h, tmp, u)
    return [x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(n)]


class Plant:
    """A model, its state, its dead zones and the RK4 substep count (plant-daemon's PlantSim)."""

    def __init__(self, model, x0: list, dead_zones: list, substeps: int):
        assert len(x0) == sum(model.orders) and len(dead_zones) == len(model.orders)
        self.model, self.x, self.dead_zones, self.substeps = model, list(x0), dead_zones, substeps
        self.n = len(model.orders)

    def output(self) -> list:
        return self.model.output(self.x)

    def advance(self, t_k: float, period_s: float, v: list) -> list:
        """Holds v over [t_k, t_k + T] through the dead zone; returns u = DZ(v)."""
        u = [dz.apply(vi) for dz, vi in zip(self.dead_zones, v)]
        h = period_s / self.substeps
        x = self.x
        try:
            for s in range(self.substeps):
                x = rk4_step(self.model.derivative, t_k + s * h, h, x, u)
        except (ValueError, OverflowError):
            # Python's math raises where Rust's f64 gives NaN (sin(inf)): the state is not
            # finite, and the bound check stops the run cleanly.
            x = [math.nan] * len(x)
        self.x = x
        return u


def example1_plant(substeps: int) -> Plant:
    """configs/example1.toml's [plant]: x(0) and the dead zones DZ_1, DZ_2."""
    return Plant(
        Example1(),
        x0=[0.2, 0.3, 0.1, 0.1],
        dead_zones=[DeadZone(2.0, 1.0, 1.0, 1.0), DeadZone(1.5, 1.0, 1.0, 2.0)],
        substeps=substeps,
    )


def arm_plant(substeps: int) -> Plant:
    """The worked example's arm: x(0) = (0.3 rad, 0), an amplifier dead zone the controller does
    not know."""
    return Plant(Arm(), x0=[0.3, 0.0], dead_zones=[DeadZone(1.2, 1.0, 0.5, 0.4)],
                 substeps=substeps)


MODELS = {"example1": example1_plant, "arm": arm_plant}


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------

_UNITS_NS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000, "m": 60_000_000_000}


def parse_duration_ns(text: str) -> int:
    """`1ms`, `0.5ms`, `100us`, `20s`, `2m`: a number with a unit, as fuzzloop spells them."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*(ns|us|ms|s|m)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a duration: write a number with a unit, one of ns, us, ms, s, m "
            "(e.g. 1ms, 100us, 20s)"
        )
    # Decimal arithmetic on the digits, so that 0.1ms is exactly 100000 ns.
    whole, _, frac = m.group(1).partition(".")
    scale = _UNITS_NS[m.group(2)]
    ns = int(whole or "0") * scale
    if frac:
        ns += int(frac) * scale // 10 ** len(frac)
    if ns <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be longer than zero")
    return ns


def parse_args(argv):
    ap = argparse.ArgumentParser(
        description="A fuzzloop plant (Example 1, or the worked example's arm) in Python over "
        "iceoryx2: it owns the clock and "
        "closes the loop with controller-daemon.",
    )
    ap.add_argument("--model", choices=sorted(MODELS), default="example1",
                    help="the plant: example1 (Tong & Li, Example 1; default) or arm (the worked "
                    "example of configs/README.md, n = 1)")
    ap.add_argument("--loop-name", default=os.environ.get("FUZZLOOP_LOOP_NAME") or "example1",
                    help="the loop name; services are fuzzloop/<loop>/... (default "
                    "$FUZZLOOP_LOOP_NAME, else example1, controller-daemon --example 1's)")
    ap.add_argument("--period", type=parse_duration_ns, default=1_000_000, metavar="T",
                    help="the period T with a unit (default 1ms); must equal the controller's")
    ap.add_argument("--duration", type=parse_duration_ns, default=20_000_000_000, metavar="D",
                    help="how long to run (default 20s): N = round(D / T) ticks")
    ap.add_argument("--lockstep", action="store_true",
                    help="no clock: wait for every command with no deadline (deterministic; the "
                    "trace equals `fuzzloop sim`)")
    ap.add_argument("--no-telemetry", action="store_true",
                    help="do not publish the true state (descriptor flag 1 off)")
    ap.add_argument("--command-deadline", type=float, default=0.5, metavar="FRACTION",
                    help="how long after t_k the command is waited for, as a fraction of T in "
                    "(0, 1) (default 0.5)")
    ap.add_argument("--spin-window", type=parse_duration_ns, default=300_000, metavar="W",
                    help="sleep until W before each deadline, then spin (default 300us; Python's "
                    "sleep is coarser than Rust's)")
    ap.add_argument("--wait", choices=["spin", "blocking"], default="spin",
                    help="how to wait for the command in real time: spin (default) or blocking "
                    "(the command-event listener; less CPU, more delay)")
    ap.add_argument("--watchdog-ticks", type=int, default=10, metavar="K",
                    help="after K ticks in a row without a valid command, apply v = 0 (the safe "
                    "state) until commands return (default 10; off in lockstep)")
    ap.add_argument("--core", type=int, default=0,
                    help="pin the plant to this CPU core (default 0, loop.plant_core's default; "
                    "-1: do not pin). A refusal is reported, not fatal")
    ap.add_argument("--substeps", type=int, default=10,
                    help="RK4 substeps per period (default 10, plant-daemon's)")
    ap.add_argument("--bound", type=float, default=1e6,
                    help="stop (exit 3) when a state leaves +-bound or is not finite (default 1e6)")
    ap.add_argument("--controller-timeout", type=parse_duration_ns, default=30_000_000_000,
                    metavar="D", help="how long to wait for a controller's hello (default 30s)")
    ap.add_argument("--prefix", default=os.environ.get("FUZZLOOP_IOX_PREFIX") or None,
                    help="iceoryx2 global.prefix (default $FUZZLOOP_IOX_PREFIX, else this "
                    "user's fuzzloop_u<uid>_)")
    ap.add_argument("--root", default=os.environ.get("FUZZLOOP_IOX_ROOT") or None,
                    help="iceoryx2 global.root-path (default $FUZZLOOP_IOX_ROOT, else this "
                    "user's /tmp/fuzzloop-<uid>/)")
    ap.add_argument("--csv", metavar="FILE",
                    help="write the plant's rows (seq,t,y..,x..,v..,u..,late) to FILE at the end")
    ap.add_argument("--protocol-version", type=int, default=PROTOCOL_VERSION,
                    help=argparse.SUPPRESS)  # for the handshake tests: announce another version
    a = ap.parse_args(argv)
    if not re.fullmatch(r"[A-Za-z0-9_-]{1,64}", a.loop_name):
        ap.error(f"--loop-name {a.loop_name!r}: 1 to 64 characters of A-Z a-z 0-9 _ -")
    if not 0.0 < a.command_deadline < 1.0:
        ap.error(f"--command-deadline must be in (0, 1), got {a.command_deadline}")
    if a.duration < a.period:
        ap.error("--duration must be at least one period")
    if a.substeps < 1 or a.watchdog_ticks < 1:
        ap.error("--substeps and --watchdog-ticks must be >= 1")
    return a


def say(msg: str) -> None:
    print(f"plant.py: {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------------------
# iceoryx2: the services of PROTOCOL.md section 2, opened with exactly its settings.
# --------------------------------------------------------------------------------------------

PUBSUB_SETTINGS = {  # service: (payload, history, buffer); all: 1 publisher, 4 subscribers, 8 nodes
    # The handshake services first (PROTOCOL.md section 3); plant-output only after the accepted
    # hello (Loop.open_output), so that a controller of another version reads our version.
    "descriptor": (PlantDescriptor, 1, 2),
    "hello": (ControllerHello, 1, 2),
    "plant-output": (PlantOutput, 0, 4),
    "command": (Command, 0, 4),
    "telemetry": (Telemetry, 0, 1024),
}


def default_domain(prefix, root):
    """The iceoryx2 domain in force (PROTOCOL.md section 2): the given prefix and root, else this
    OS user's own, `fuzzloop_u<uid>_` and `/tmp/fuzzloop-<uid>/`."""
    uid = os.geteuid()
    prefix = prefix or f"fuzzloop_u{uid}_"
    root = root or f"/tmp/fuzzloop-{uid}/"
    return prefix, root if root.endswith("/") else root + "/"


def global_mgmt_files(prefix):
    """iceoryx2's node counters of `prefix` in /dev/shm: <prefix><40 hex>_node.<ver>.global_mgmt."""
    pat = re.compile(re.escape(prefix) + r"[0-9a-f]{40}_node\..*\.global_mgmt")
    try:
        return sorted("/dev/shm/" + n for n in os.listdir("/dev/shm") if pat.fullmatch(n))
    except OSError:
        return []


def domain_problem(path, must_exist, directory):
    """Why `path` is not this user's own (PROTOCOL.md section 2), or None."""
    import stat
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return f"{path} does not exist" if must_exist else None
    kind_ok = stat.S_ISDIR(st.st_mode) if directory else stat.S_ISREG(st.st_mode)
    if not kind_ok:
        return f"{path} is not a {'directory' if directory else 'regular file'}"
    if st.st_uid != os.geteuid():
        return f"{path} is owned by uid {st.st_uid}, not by this process's uid {os.geteuid()}"
    if directory and st.st_mode & 0o022:
        return f"{path} is writable by group or others (mode {st.st_mode & 0o7777:o})"
    return None


def refuse_domain(problem):
    say(f"refusing the iceoryx2 domain: {problem}; remove it once no loop of this domain runs, "
        "or choose a domain of your own (FUZZLOOP_IOX_PREFIX, FUZZLOOP_IOX_ROOT)")
    raise SystemExit(1)


def domain_before(prefix, root):
    """PROTOCOL.md section 2, before the node: the root and the existing node counters are ours."""
    existing = global_mgmt_files(prefix)
    for problem in [domain_problem(root, False, True)] + [
            domain_problem(f, False, False) for f in existing]:
        if problem:
            refuse_domain(problem)
    return existing


def domain_after(prefix, root, existing):
    """PROTOCOL.md section 2, after the node: a node counter this process created gets 0600 (iceoryx2
    makes it 0666); one that existed must be 0600 within a second (its creator's chmod)."""
    for problem in [domain_problem(root, True, True)]:
        if problem:
            refuse_domain(problem)
    for f in global_mgmt_files(prefix):
        problem = domain_problem(f, False, False)
        if problem:
            refuse_domain(problem)
        if f not in existing:
            try:
                os.chmod(f, 0o600)
            except FileNotFoundError:
                pass
            continue
        deadline = time.monotonic() + 1.0
        while True:
            try:
                mode = os.lstat(f).st_mode & 0o7777
            except FileNotFoundError:
                break
            if not mode & 0o022:
                break
            if time.monotonic() >= deadline:
                refuse_domain(f"{f} is writable by group or others (mode {mode:o}) and was not "
                              "made by a fuzzloop process (they set 600)")
            time.sleep(0.01)


class Loop:
    """The plant's end of loop `name`: node, services and ports. `close()` drops them in order."""

    def __init__(self, iox2, name: str, prefix, root, listen: bool):
        self.iox2 = iox2
        prefix, root = default_domain(prefix, root)
        cfg = iox2.config.default()
        cfg.global_cfg.prefix = iox2.FileName.new(prefix)
        cfg.global_cfg.root_path = iox2.Path.new(root)
        existing = domain_before(prefix, root)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new("fuzzloop-plant-py"))
            .config(cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        domain_after(prefix, root, existing)
        self.base = base = f"fuzzloop/{name}/"
        self.svc = {what: self._pubsub(base + what, *s)
                    for what, s in PUBSUB_SETTINGS.items() if what != "plant-output"}
        ev_out = self._event(base + "plant-output-event")
        ev_cmd = self._event(base + "command-event")
        self.events = [ev_out, ev_cmd]
        self.output_pub = None
        try:
            # The descriptor publisher first: a second plant on this loop is refused here.
            self.descriptor_pub = self.svc["descriptor"].publisher_builder().create()
        except Exception as e:  # noqa: BLE001 - iceoryx2 raises its own exception types
            raise SystemExit(self._fail(
                f"cannot publish on {base}descriptor: {e!r} (another plant already runs on "
                f"loop `{name}`? stop it or use another --loop-name)", 1))
        self.telemetry_pub = self.svc["telemetry"].publisher_builder().create()
        self.hello_sub = self.svc["hello"].subscriber_builder().create()
        self.command_sub = self.svc["command"].subscriber_builder().create()
        self.notifier = (
            ev_out.notifier_builder()
            .default_event_id(iox2.EventId.new(EVENT_SAMPLE_PUBLISHED))
            .create()
        )
        self.listener = ev_cmd.listener_builder().create() if listen else None

    def open_output(self) -> None:
        """plant-output, its payload the one that changes with the protocol version: opened once
        a controller accepted our descriptor (PROTOCOL.md section 3)."""
        if self.output_pub is None:
            self.svc["plant-output"] = self._pubsub(self.base + "plant-output",
                                                    *PUBSUB_SETTINGS["plant-output"])
            self.output_pub = self.svc["plant-output"].publisher_builder().create()

    @staticmethod
    def _fail(msg: str, code: int) -> int:
        say(msg)
        return code

    def _pubsub(self, name, payload, history, buffer):
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .publish_subscribe(payload)
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .max_publishers(1)
            .max_subscribers(4)
            .max_nodes(8)
            .enable_safe_overflow(True)
            .open_or_create()
        )

    def _event(self, name):
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .event()
            .max_notifiers(1)
            .max_listeners(4)
            .max_nodes(8)
            .event_id_max_value(255)
            .open_or_create()
        )

    def controller_connected(self) -> bool:
        out = self.svc.get("plant-output")
        return out is not None and out.dynamic_config.number_of_subscribers > 0

    def controller_present(self) -> bool:
        return self.svc["command"].dynamic_config.number_of_publishers > 0

    def send(self, publisher, value) -> None:
        publisher.loan_uninit().write_payload(value).send()

    def close(self) -> None:
        """Ports first, then services, then the node: iceoryx2 then removes our files. A sample
        still queued when its publisher goes is lost, so a recorder gets 50 ms to drain the last
        telemetry first (PROTOCOL.md section 8)."""
        time.sleep(0.05)
        ports = [self.listener, self.notifier, self.command_sub, self.hello_sub,
                 self.telemetry_pub, self.descriptor_pub, self.output_pub]
        for p in ports:
            if p is not None:
                p.delete()
        self.svc.clear()
        self.events.clear()
        self.node = None


# --------------------------------------------------------------------------------------------
# Handshake: PROTOCOL.md section 3.
# --------------------------------------------------------------------------------------------


def mismatch_message(bits: int, plant: tuple, controller: tuple) -> str:
    """The one-line refusal, worded as fuzzloop-protocol's `Mismatch` (version, outputs, inputs,
    period_ns) of each side."""
    (pv, po, pi, pp), (cv, co, ci, cp) = plant, controller
    parts = []
    if bits & MISMATCH_VERSION:
        old = "plant" if pv < cv else "controller"
        parts.append(f"protocol version: plant {pv}, controller {cv} (the {old} speaks protocol "
                     f"v{min(pv, cv)}; update it to v{max(pv, cv)}: see PROTOCOL.md)")
    if bits & MISMATCH_OUTPUTS:
        parts.append(f"outputs: plant {po}, controller {co}")
    if bits & MISMATCH_INPUTS:
        parts.append(f"inputs: plant {pi}, controller {ci}")
    if bits & MISMATCH_PERIOD:
        parts.append(f"period: plant {pp} ns, controller {cp} ns")
    if bits & MISMATCH_INVALID:
        parts.append("invalid descriptor")
    return "protocol mismatch, the loop does not start: " + "; ".join(parts)


def make_descriptor(a, plant: Plant, run_id: int) -> PlantDescriptor:
    period = a.period
    budget = min(max(round(a.command_deadline * period), 1), max(period - 1, 1))
    telemetry = not a.no_telemetry
    d = PlantDescriptor(
        protocol_version=a.protocol_version,
        flags=(DESCRIPTOR_FLAG_TELEMETRY if telemetry else 0)
        | (DESCRIPTOR_FLAG_LOCKSTEP if a.lockstep else 0),
        run_id=run_id,
        period_ns=period,
        command_budget_ns=budget,
        n_outputs=plant.n,
        n_inputs=plant.n,
        n_states=len(plant.x) if telemetry else 0,
        watchdog_ticks=0 if a.lockstep else a.watchdog_ticks,
        plant_name=encode_name(plant.model.name, PLANT_NAME_LEN),
        # The safe command is v = 0 (Runner.missed): rule zero, no ramp.
        safe_rule=SAFE_RULE_ZERO,
        safe_ramp_ticks=0,
    )
    if telemetry:
        for i, m in enumerate(plant.model.orders):
            d.state_orders[i] = m
    outs, ins = plant.model.signal_names
    for i, s in enumerate(outs):
        d.signal_names[i] = encode_name(s, SIGNAL_NAME_LEN)
    for j, s in enumerate(ins):
        d.signal_names[MAX_OUTPUTS + j] = encode_name(s, SIGNAL_NAME_LEN)
    return d


def read_hello(lp: Loop, d: PlantDescriptor):
    """Drains the hello queue: ("accepted", controller_id), ("refused", message) or None.
    Hellos for other run ids (an earlier plant's) are skipped."""
    s = lp.hello_sub.receive()
    while s is not None:
        h = s.payload().contents
        run_id, status, bits, controller_id = h.run_id, h.status, h.mismatch, h.controller_id
        theirs = (h.protocol_version, h.n_outputs, h.n_inputs, h.period_ns)
        del h
        s.delete()
        if run_id == d.run_id and status == HELLO_ACCEPTED:
            return ("accepted", controller_id)
        if run_id == d.run_id:
            ours = (d.protocol_version, d.n_outputs, d.n_inputs, d.period_ns)
            # A refusal without bits (a foreign controller's bug) still refuses.
            return ("refused", mismatch_message(bits or MISMATCH_INVALID, ours, theirs))
        s = lp.hello_sub.receive()
    return None


def handshake(lp: Loop, d: PlantDescriptor, a, stop) -> int:
    """Publishes `d` and re-publishes it every 100 ms until a hello for its run id arrives.
    Returns 0 when accepted (and the controller's output subscriber is connected) or stopped,
    3 when refused or timed out."""
    lp.send(lp.descriptor_pub, d)
    started = last_resend = last_note = time.monotonic_ns()
    while True:
        if stop.requested:
            say("stopped before a controller answered")
            return 0
        answer = read_hello(lp, d)
        if answer is not None:
            kind, detail = answer
            if kind == "refused":
                say(detail)
                return 3
            say(f"accepted by controller {detail:#018x}")
            # The version matches: now open plant-output (PROTOCOL.md section 3).
            lp.open_output()
            break
        # History reaches a late subscriber only when the publisher updates its connections.
        lp.descriptor_pub.update_connections()
        now = time.monotonic_ns()
        if now - last_resend >= DESCRIPTOR_RESEND_PERIOD_NS:
            lp.send(lp.descriptor_pub, d)
            last_resend = now
        if now - started >= a.controller_timeout:
            say(f"no controller answered on loop `{a.loop_name}` within "
                f"{a.controller_timeout / 1e9:g} s: is controller-daemon running with the same "
                "loop name, period, iceoryx2 prefix and root?")
            return 3
        if now - last_note >= 5_000_000_000:
            say(f"waiting for a controller on loop `{a.loop_name}` "
                f"({(now - started) // 1_000_000_000} s)")
            last_note = now
        time.sleep(0.001)
    # The controller created its subscriber before answering; wait until we see it, so that
    # y_0 is not lost (history 0 reaches only the subscribers connected at send).
    while not lp.controller_connected():
        if stop.requested:
            return 0
        time.sleep(0.0002)
    return 0


# --------------------------------------------------------------------------------------------
# The loop
# --------------------------------------------------------------------------------------------


class Stop:
    """SIGINT/SIGTERM set a flag; the loop publishes a LAST sample and stops after that tick."""

    def __init__(self):
        self.requested = False
        signal.signal(signal.SIGINT, self._set)
        signal.signal(signal.SIGTERM, self._set)

    def _set(self, _sig, _frame):
        self.requested = True


def percentile(sorted_ns: list, q: float) -> float:
    if not sorted_ns:
        return float("nan")
    return sorted_ns[min(len(sorted_ns) - 1, int(q * len(sorted_ns)))]


class Runner:
    """One run of the plant: N ticks, real time or lockstep."""

    def __init__(self, a, plant: Plant, lp: Loop, run_id: int, stop: Stop):
        self.a, self.plant, self.lp, self.run_id, self.stop = a, plant, lp, run_id, stop
        self.n = plant.n
        self.period_ns = a.period
        self.period_s = a.period / 1e9  # Duration::as_secs_f64 of a whole number of ns
        self.ticks = round(a.duration / a.period)
        self.budget_ns = min(max(round(a.command_deadline * a.period), 1), max(a.period - 1, 1))
        self.telemetry = not a.no_telemetry
        self.v = [0.0] * self.n  # the command held; zero until the first one arrives
        self.late_commands = self.overruns = self.stale = self.rejected = 0
        self.missed_in_row = 0
        self.safe = False
        self.controller_done = False
        self.control_delay_ns = []
        self.rows = [] if a.csv else None
        self.y_msg = PlantOutput(run_id=run_id, n_outputs=self.n, n_inputs=self.n)
        # What was applied over the last tick, for the next sample (PROTOCOL.md section 7):
        # (kind, seq, episode_start, v). Before tick 0: none.
        self.applied = (APPLIED_NONE, NO_SEQ, NO_TICK, [0.0] * self.n)
        self.last_seq = None  # the seq of the last command applied
        self.tel_msg = Telemetry(run_id=run_id, n_states=len(plant.x), n_inputs=self.n)

    def t(self, k: int) -> float:
        return k * self.period_s  # plant-daemon's `k as f64 * period_s`

    def publish_output(self, k: int, y: list, deadline_ns: int, flags: int) -> int:
        m = self.y_msg
        m.seq, m.t_plant_s, m.deadline_ns, m.flags = k, self.t(k), deadline_ns, flags
        for i in range(self.n):
            m.y[i] = y[i]
        kind, seq, episode, v = self.applied
        m.applied_kind, m.applied_seq, m.episode_start = kind, seq, episode
        for i in range(self.n):
            m.applied_v[i] = v[i]
        now = time.monotonic_ns()
        # t_pub_ns >= deadline_ns (PROTOCOL.md); in lockstep the virtual grid may run ahead of
        # the clock, and the controller does not check the stamps there.
        m.t_pub_ns = now if self.a.lockstep else max(now, deadline_ns)
        self.lp.send(self.lp.output_pub, m)
        self.lp.notifier.notify()
        return now

    def take_command(self, k: int):
        """Drains the command queue: the command answering k (as a list), or None. Counts the
        others: stale (answers an earlier tick: discarded, not a fault) or rejected."""
        found = None
        s = self.lp.command_sub.receive()
        while s is not None:
            c = s.payload().contents
            run_id, seq, n_in, flags = c.run_id, c.seq, c.n_inputs, c.flags
            v = [c.v[i] for i in range(min(n_in, MAX_INPUTS))]
            del c
            s.delete()
            valid = (
                1 <= n_in <= MAX_INPUTS
                and flags & ~COMMAND_FLAGS_KNOWN == 0
                and all(math.isfinite(x) for x in v)
                and n_in == self.n
                and run_id == self.run_id
            )
            if not valid or seq > k or (seq == k and found is not None):
                self.rejected += 1
            elif seq < k:
                self.stale += 1
            else:
                found = (v, flags)
            s = self.lp.command_sub.receive()
        return found

    def apply(self, cmd, recv_ns: int, from_ns: int) -> None:
        v, flags = cmd
        self.v = v
        self.control_delay_ns.append(recv_ns - from_ns)
        self.controller_done = bool(flags & COMMAND_FLAG_LAST)
        self.missed_in_row = 0
        self.safe = False

    def missed(self) -> None:
        """No valid command in time: hold the previous one; after K in a row, the safe state."""
        self.late_commands += 1
        self.missed_in_row += 1
        if not self.a.lockstep and self.missed_in_row >= self.a.watchdog_ticks and not self.safe:
            self.safe = True
        if self.safe or self.controller_done:
            self.v = [0.0] * self.n

    def finish_tick(self, k: int, y: list, held: bool):
        """Advances over [t_k, t_{k+1}], publishes telemetry, checks the bound. Returns an abort
        reason or None."""
        x = self.plant.x
        t_k = self.t(k)
        u = self.plant.advance(t_k, self.period_s, self.v)
        self.note_applied(k, held)
        if self.telemetry:
            m = self.tel_msg
            m.seq, m.t_plant_s = k, t_k
            m.flags = (TELEMETRY_FLAG_HELD if held else 0) | (TELEMETRY_FLAG_SAFE if self.safe else 0)
            for i, xi in enumerate(x):
                m.x[i] = xi
            for i in range(self.n):
                m.v[i] = self.v[i]
                m.u[i] = u[i]
            self.lp.send(self.lp.telemetry_pub, m)
        if self.rows is not None:
            self.rows.append((k, t_k, y, x, list(self.v), u, int(held)))
        for i, xi in enumerate(self.plant.x):
            if not math.isfinite(xi):
                return f"plant state x[{i}] is not finite ({xi!r}) at t = {self.t(k + 1)} s"
            if abs(xi) > self.a.bound:
                return f"plant state x[{i}] = {xi!r} at t = {self.t(k + 1)} s is outside +-{self.a.bound:g}"
        return None

    def note_applied(self, k: int, held: bool) -> None:
        """What tick k applied, for sample k + 1: new (its own command), else held, safe or none,
        with the first tick of the run of ticks without a fresh command (PROTOCOL.md section 7)."""
        v = list(self.v)
        if not held:
            self.last_seq = k
            self.applied = (APPLIED_NEW, k, NO_TICK, v)
            return
        episode = self.applied[2] if self.applied[2] != NO_TICK else k
        if self.safe or self.controller_done:
            self.applied = (APPLIED_SAFE, NO_SEQ, episode, v)
        elif self.last_seq is not None:
            self.applied = (APPLIED_HELD, self.last_seq, episode, v)
        else:
            self.applied = (APPLIED_NONE, NO_SEQ, episode, v)

    def realtime(self, start_ns: int):
        """The clock: deadline k = start + k*T. Policy `skip`: a tick whose command deadline has
        already passed when the plant gets to it (the process was descheduled) is not published;
        it is integrated with the held command and counted in `overruns`."""
        T, budget, spin = self.period_ns, self.budget_ns, self.a.spin_window
        blocking = self.a.wait == "blocking"
        last_refresh = 0
        k = 0
        while k < self.ticks:
            deadline = start_ns + k * T
            now = time.monotonic_ns()
            # The final tick (or the one after a stop request) is always published, however late,
            # because it carries the LAST flag the controller stops on.
            final = self.stop.requested or k + 1 == self.ticks
            if now >= deadline + budget and not final:
                # Skipped: integrated with the held command, and counted by the watchdog.
                self.overruns += 1
                self.missed()
                why = self.finish_tick(k, self.plant.output(), True)
                if why:
                    return why
                k += 1
                continue
            if deadline - now > spin:
                time.sleep((deadline - spin - now) / 1e9)
            while time.monotonic_ns() < deadline:
                pass
            last = self.stop.requested or k + 1 == self.ticks
            y = self.plant.output()
            flags = (OUTPUT_FLAG_LAST if last else 0) | (OUTPUT_FLAG_SAFE_STATE if self.safe else 0)
            self.publish_output(k, y, deadline, flags)
            cmd = None
            due = deadline + budget
            now = time.monotonic_ns()
            if not self.controller_done:
                while True:
                    cmd = self.take_command(k)
                    now = time.monotonic_ns()
                    if cmd is not None or now >= due:
                        break
                    if blocking:
                        self.lp.listener.timed_wait(self.lp.iox2.Duration.from_nanos(due - now))
            if cmd is not None:
                self.apply(cmd, now, deadline)
            else:
                self.missed()
            why = self.finish_tick(k, y, cmd is None)
            if why:
                return why
            if now - last_refresh > 1_000_000_000:
                # Off the hot path: let a restarted controller see the descriptor's history.
                self.lp.descriptor_pub.update_connections()
                last_refresh = now
            k += 1
            if last:
                break
        return None

    def lockstep(self):
        """No clock: y_{k+1} is published as soon as command k is applied. deadline_ns is on the
        virtual grid start + k*T (the controller checks that it advances by T per tick)."""
        start_ns = time.monotonic_ns()
        slice_ns = 100_000_000
        Dur = self.lp.iox2.Duration
        for k in range(self.ticks):
            last = self.stop.requested or k + 1 == self.ticks
            y = self.plant.output()
            flags = OUTPUT_FLAG_LOCKSTEP | (OUTPUT_FLAG_LAST if last else 0)
            t_pub = self.publish_output(k, y, start_ns + k * self.period_ns, flags)
            cmd = None
            while not self.controller_done:
                cmd = self.take_command(k)
                if cmd is not None:
                    break
                self.lp.listener.timed_wait(Dur.from_nanos(slice_ns))
                if cmd is None and self.lp.command_sub.has_samples():
                    continue
                if self.stop.requested:
                    return None
                if not self.lp.controller_present():
                    return (f"controller_gone: the controller left the loop while tick {k} "
                            "waited for its command")
            if cmd is not None:
                self.apply(cmd, time.monotonic_ns(), t_pub)
            else:
                self.missed()
            why = self.finish_tick(k, y, cmd is None)
            if why:
                return why
            if last:
                break
        return None

    def write_csv(self, path: str) -> None:
        n, ns = self.n, len(self.plant.x)
        names = [f"x{i + 1}{j + 1}" for i, m in enumerate(self.plant.model.orders) for j in range(m)]
        head = (["seq", "t"] + [f"y{i + 1}" for i in range(n)] + names
                + [f"v{i + 1}" for i in range(n)] + [f"u{i + 1}" for i in range(n)] + ["late"])
        with open(path, "w", encoding="utf-8") as f:
            f.write(",".join(head) + "\n")
            for k, t, y, x, v, u, late in self.rows:
                vals = [repr(float(z)) for z in (t, *y[:n], *x[:ns], *v[:n], *u[:n])]
                f.write(f"{k}," + ",".join(vals) + f",{late}\n")


def main(argv=None) -> int:
    a = parse_args(argv)
    check_layouts()
    try:
        import iceoryx2 as iox2
    except ImportError:
        say("the iceoryx2 package is missing: pip install -r examples/python-plant/requirements.txt")
        return 1
    iox2.set_log_level(iox2.LogLevel.Error)

    if a.core >= 0:
        try:
            os.sched_setaffinity(0, {a.core})
        except OSError as e:
            say(f"cannot pin to core {a.core}: {e} (running unpinned)")
    plant = MODELS[a.model](a.substeps)
    run_id = random.SystemRandom().getrandbits(64)
    stop = Stop()
    listen = a.lockstep or a.wait == "blocking"
    try:
        lp = Loop(iox2, a.loop_name, a.prefix, a.root, listen)
    except SystemExit as e:
        return int(e.code)
    except Exception as e:  # noqa: BLE001
        say(f"cannot set up iceoryx2 for loop `{a.loop_name}`: {e!r}")
        return 1
    try:
        d = make_descriptor(a, plant, run_id)
        r = Runner(a, plant, lp, run_id, stop)
        mode = "lockstep" if a.lockstep else "real time"
        say(f"{plant.model.name} on loop `{a.loop_name}`, run {run_id:#018x}, {r.ticks} ticks of "
            f"{a.period / 1e6:g} ms ({mode}); waiting for a controller")
        code = handshake(lp, d, a, stop)
        if code != 0 or stop.requested:
            return code
        # No garbage-collector pauses in the loop: it allocates only short-lived lists, which
        # reference counting frees at once.
        gc.collect()
        gc.disable()
        if a.lockstep:
            why = r.lockstep()
        else:
            lead = max(10 * a.period, 2_000_000)
            why = r.realtime(time.monotonic_ns() + lead)
        gc.enable()
        done = len(r.control_delay_ns) + r.late_commands
        cd = sorted(r.control_delay_ns)
        say(f"{done} ticks, {r.late_commands} late commands, {r.overruns} overruns, "
            f"{r.stale} stale, {r.rejected} rejected; control delay p50 "
            f"{percentile(cd, 0.5) / 1e3:.1f} us, p99 {percentile(cd, 0.99) / 1e3:.1f} us")
        if r.rows is not None:
            r.write_csv(a.csv)
            say(f"wrote {a.csv}")
        if why:
            say(f"stopped early: {why}")
            return 3
        return 0
    finally:
        lp.close()


if __name__ == "__main__":
    sys.exit(main())
