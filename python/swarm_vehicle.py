"""swarm_vehicle: write a swarm vehicle's controller in Python.

A controller written with this module runs as its own vehicle process of a ``swarm run``
and talks to the world process over the run's iceoryx2 services, zero-copy, exactly as
swarm's own vehicle loop does (``crates/swarm-ipc/src/vehicle_loop.rs``)::

    import swarm_vehicle as sv

    class MyController:
        def __init__(self, ctx: sv.Context): ...
        def step(self, inp: sv.Input) -> sv.Output:
            return sv.Output(command=(u1_mps, u2_radps), outbox=[sv.User(tag, data)])

    if __name__ == "__main__":
        sv.main(MyController)

and in the scenario (see ``crates/swarm-scenario/src/controllers.rs``)::

    [controllers.ugv]
    command = ".venv/bin/python"
    args = ["path/to/my_controller.py"]

The supervisor then starts every UGV as ``.venv/bin/python path/to/my_controller.py
vehicle ugv-3 --scenario <run dir>/scenario.toml …`` with the run's iceoryx2 prefix in
``SWARM_PREFIX`` (``--prefix`` is accepted too); :func:`main` parses that command line,
connects, and calls ``step`` once per input of the world.

What a controller sees
    ``Context`` (at build time): the vehicle's name and dense index, the resolved scenario
    as a dict (``tomllib``), its ``[controllers.*.params]``, the control period, and for a
    restarted vehicle (``--rejoin``) the sim time and its body's state at the rejoin.
    ``Input`` (each step): tick, sim time, own state (:class:`UgvState` or
    :class:`UavState`), and the inbox: :class:`Message` objects (sender, sent_s,
    delivered_s, payload = :class:`UavBeacon`, :class:`UgvStatus` or :class:`User`).
    ``Output``: the command (UGV: ``(u1_mps, u2_radps)``; UAV: four rotor speeds in rad/s)
    and the outbox, a list of payloads to broadcast.

Protocol (the same as the Rust vehicle's)
    * The iceoryx2 configuration is the run's: ``config/iceoryx2.toml`` in the directory
      of ``--scenario`` (the run directory, where the supervisor writes it), else
      ``swarm_ipc::config`` rebuilt (the run's prefix, the root ``/dev/shm/swarm-<uid>/``,
      no scans for dead nodes). The node is named after the vehicle.
    * The controller is built before the services are opened (so that one that cannot be
      built fails before the world waits for it), except on ``--rejoin``: then it is
      built on the first input, from the body's state in it.
    * The services ``swarm/in/<index>`` (``InHeader`` + ``[WireRef]`` and its event),
      ``swarm/out/<index mod 16>`` (``OutHeader`` + ``[WireRadio]``), the event
      ``swarm/out`` and ``swarm/radio``
      (``FrameHeader`` + ``[WireRadio]``) are opened with retries until
      ``--connect-timeout-s``; a ``TICK_HELLO`` sample with an empty outbox comes first.
    * Each input's inbox holds references into the radio frame of the same tick; they are
      resolved exactly as ``swarm_wire::decode_input`` does. Entries that resolve to no
      message (a missing frame, a bad index, a message that does not decode) are lost,
      never guessed, and reported once on stderr. An input whose own state does not
      decode is no step (reported once); the world records the missed answer.
    * Lockstep answers every input, in order. Realtime answers each batch of inputs as it
      arrives (the latest state with the inbox messages of every input of the batch), in
      place of the Rust vehicle's own control-rate timer: the world sends at the control
      rate, so a Python vehicle steps at that rate too, phase-locked to the world.
    * ``EVENT_STOP`` on the input event, or SIGTERM: exit 0. The world's pid
      (``--world-pid``) gone: exit 1 with a message on stderr.
    * An exception raised by the controller is not caught: the process exits 1 with its
      traceback on stderr, and the scenario's restart policy applies.

``--profile``, ``--trace``, ``--live``, ``--run-dir`` and ``--spin-us`` are accepted and
ignored (no profile, trace or live files are written; lockstep blocks on its event at
once).

Zero-copy: received headers and slices are read in place through ctypes views of the
shared memory (:meth:`ctypes.Structure.from_address`), and the answer is written in place
into the loaned sample; only the decoded Python objects handed to the controller are
copies.
"""

from __future__ import annotations

import argparse
import ctypes
import enum
import math
import os
import signal
import stat
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import iceoryx2 as iox2

__all__ = [
    "Context",
    "Controller",
    "Input",
    "Message",
    "Output",
    "Phase",
    "UavBeacon",
    "UavState",
    "UgvState",
    "UgvStatus",
    "User",
    "main",
    "run",
]

# --------------------------------------------------------------------------------------
# Wire types: mirrors of crates/swarm-wire/src/lib.rs (same fields, order, types,
# padding and type names; tests/python.rs checks the layout against Rust's).
# --------------------------------------------------------------------------------------

#: Event id of "a new input is ready" / "a reply is ready".
EVENT_DATA = 0
#: Event id by which the world tells a vehicle to stop.
EVENT_STOP = 1
#: ``OutHeader.tick`` of a vehicle's first sample: "I am connected".
TICK_HELLO = 2**64 - 1

#: Body kinds of a state or command.
KIND_UAV = 1
KIND_UGV = 2

#: Radio payload kinds.
RADIO_UAV_BEACON = 1
RADIO_UGV_STATUS = 2
RADIO_USER = 3
#: Size of a user message's opaque block (bytes).
USER_PAYLOAD_MAX = 32

#: The reply-ready event, and the stem of the output shards' names.
OUTPUT_SERVICE = "swarm/out"
#: Vehicle ``i`` publishes its replies on shard ``i mod OUTPUT_SHARDS``
#: (``swarm_wire::OUTPUT_SHARDS``).
OUTPUT_SHARDS = 16
FRAME_SERVICE = "swarm/radio"
#: How many radio frames a vehicle's subscriber holds (``swarm_ipc::FRAME_BUFFER``).
FRAME_BUFFER = 4


def input_service(index: int) -> str:
    """The name of vehicle ``index``'s input service."""
    return f"swarm/in/{index}"


def output_service(index: int) -> str:
    """The publish-subscribe service vehicle ``index`` sends its replies on
    (``swarm_wire::output_service``)."""
    return f"{OUTPUT_SERVICE}/{index % OUTPUT_SHARDS}"


def radio_capacity(n_vehicles: int) -> int:
    """Capacity of one inbox / outbox sample (``swarm_controller::inbox_capacity``)."""
    return 4 * n_vehicles + 16


class WireRadio(ctypes.Structure):
    """One radio message on the wire (``swarm.WireRadio.v1``)."""

    _fields_ = [
        ("sender", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("sent_s", ctypes.c_double),
        ("delivered_s", ctypes.c_double),
        ("data", ctypes.c_double * 4),
        ("flag", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "swarm.WireRadio.v1"


class WireRef(ctypes.Structure):
    """One inbox entry: a reference into the tick's radio frame (``swarm.WireRef.v1``)."""

    _fields_ = [
        ("frame_index", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("delivered_s", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "swarm.WireRef.v1"


class FrameHeader(ctypes.Structure):
    """Header of a tick's radio frame (``swarm.FrameHeader.v1``)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("sent_mono_ns", ctypes.c_uint64),
        ("n_messages", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "swarm.FrameHeader.v1"


class InHeader(ctypes.Structure):
    """Header of the world's sample to one vehicle (``swarm.InHeader.v2``)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("t_s", ctypes.c_double),
        ("sent_mono_ns", ctypes.c_uint64),
        ("kind", ctypes.c_uint32),
        ("n_inbox", ctypes.c_uint32),
        ("state", ctypes.c_double * 12),
    ]

    @staticmethod
    def type_name() -> str:
        return "swarm.InHeader.v2"


class OutHeader(ctypes.Structure):
    """Header of a vehicle's reply (``swarm.OutHeader.v2``)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("sent_mono_ns", ctypes.c_uint64),
        ("vehicle", ctypes.c_uint32),
        ("kind", ctypes.c_uint32),
        ("n_outbox", ctypes.c_uint32),
        # the hello's flags (0: this vehicle uses the events, not the futex barrier)
        ("flags", ctypes.c_uint32),
        ("command", ctypes.c_double * 4),
        # the hello's identity token (``swarm_wire::Token``, from $SWARM_VEHICLE_TOKEN); 0 otherwise
        ("token", ctypes.c_uint64 * 2),
    ]

    @staticmethod
    def type_name() -> str:
        return "swarm.OutHeader.v2"


#: The environment variable that gives a vehicle process its identity token
#: (``swarm_wire::TOKEN_ENV``): 32 hex digits, which its hello carries.
TOKEN_ENV = "SWARM_VEHICLE_TOKEN"


def parse_token(text: str | None) -> tuple[int, int]:
    """A token's two words (``swarm_wire::parse_token``); (0, 0) when there is none (a
    vehicle started by hand)."""
    if text is None:
        return (0, 0)
    if len(text) != 32 or any(c not in "0123456789abcdefABCDEF" for c in text) or int(text, 16) == 0:
        raise VehicleError(f"{TOKEN_ENV}: a vehicle token is 32 hex digits, not {text[:40]!r}")
    return (int(text[:16], 16), int(text[16:], 16))


#: Every mirrored wire type (for layout checks).
WIRE_TYPES = (WireRadio, WireRef, FrameHeader, InHeader, OutHeader)

# --------------------------------------------------------------------------------------
# What a controller sees and returns
# --------------------------------------------------------------------------------------


class Phase(enum.IntEnum):
    """A UGV's mission phase, as its status message reports it (``swarm_model::radio::Phase``)."""

    WAITING = 0
    APPROACH = 1
    SURROUND = 2
    TO_SLOT = 3
    PARKED = 4
    HALTED = 5


@dataclass(frozen=True)
class UavBeacon:
    """The UAV's beacon: its estimate of V_L (m) and whether it hovers on the target."""

    vl_x_m: float
    vl_y_m: float
    on_target: bool
    KIND = RADIO_UAV_BEACON


@dataclass(frozen=True)
class UgvStatus:
    """A UGV's status: position (m), velocity (m/s), mission phase. The world reads
    ``Phase.PARKED`` for its success figures."""

    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    phase: Phase
    KIND = RADIO_UGV_STATUS


@dataclass(frozen=True)
class User:
    """A user controller's own message: a tag (u32) and an opaque block of at most
    ``USER_PAYLOAD_MAX`` bytes (shorter blocks are padded with zeros; the scenario's
    ``radio.user_payload_bytes`` says how many may be non-zero). A received one always
    holds the full 32 bytes."""

    tag: int
    data: bytes = b""
    KIND = RADIO_USER

    def __post_init__(self) -> None:
        if not 0 <= self.tag <= 0xFFFF_FFFF:
            raise ValueError(f"a user message's tag is a u32, got {self.tag}")
        object.__setattr__(self, "data", bytes(self.data))
        if len(self.data) > USER_PAYLOAD_MAX:
            raise ValueError(f"a user message holds at most {USER_PAYLOAD_MAX} bytes, got {len(self.data)}")


Payload = UavBeacon | UgvStatus | User


@dataclass(frozen=True)
class Message:
    """One delivered radio message: who sent it (dense index: 0 the UAV, k + 1 UGV k),
    when (sim s), when it arrived here (sim s), and what it says."""

    sender: int
    sent_s: float
    delivered_s: float
    payload: Payload

    @property
    def kind(self) -> int:
        """``RADIO_UAV_BEACON``, ``RADIO_UGV_STATUS`` or ``RADIO_USER``."""
        return self.payload.KIND


@dataclass(frozen=True)
class UgvState:
    """A UGV's body: position (m) and heading (rad)."""

    x_m: float
    y_m: float
    heading_rad: float


@dataclass(frozen=True)
class UavState:
    """The UAV's body: position (m), velocity (m/s), attitude φ θ ψ (rad) and attitude
    rates (rad/s), each an (x, y, z) tuple."""

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    att: tuple[float, float, float]
    att_rate: tuple[float, float, float]


OwnState = UgvState | UavState


@dataclass(frozen=True)
class Input:
    """One control step's input."""

    tick: int
    t_s: float
    own: OwnState
    inbox: list[Message]


@dataclass
class Output:
    """One control step's answer: the command (UGV: ``(u1_mps, u2_radps)``; UAV: four
    rotor speeds, rad/s) and the radio messages to broadcast."""

    command: Sequence[float]
    outbox: list[Payload] = field(default_factory=list)


@dataclass(frozen=True)
class Context:
    """What a controller is built from."""

    #: ``uav-0``, ``ugv-3``, …
    name: str
    #: Dense index on the wire: 0 the UAV, k + 1 UGV k.
    index: int
    #: k for ``ugv-k``, None for the UAV.
    ugv: int | None
    #: The resolved scenario (the run directory's scenario.toml, every field present).
    scenario: dict[str, Any]
    #: This vehicle's ``[controllers.<name or class>.params]`` (empty without).
    params: dict[str, Any]
    #: The control period (s).
    dt_s: float
    #: ``lockstep`` or ``realtime``.
    mode: str
    #: Sim time at which the controller starts: 0, or a rejoin's first input's.
    t0_s: float
    #: None, or (a restarted vehicle, ``--rejoin``) the body's state at the rejoin.
    own: OwnState | None

    @property
    def n_ugvs(self) -> int:
        return len(self.scenario.get("ugvs", []))

    def get(self, dotted: str) -> Any:
        """A scenario value by its dotted path (``ctx.get("ugv.body.radius_m")``); a
        missing one is a ``KeyError`` naming the path."""
        v: Any = self.scenario
        for part in dotted.split("."):
            if not isinstance(v, dict) or part not in v:
                raise KeyError(
                    f"the scenario has no `{dotted}` (the supervisor hands every vehicle the resolved scenario.toml)"
                )
            v = v[part]
        return v


class Controller(Protocol):
    """What :func:`main` runs: built from a :class:`Context`, stepped once per input."""

    def step(self, inp: Input) -> Output: ...


Factory = Callable[[Context], Controller]

# --------------------------------------------------------------------------------------
# Encoding and decoding (swarm_wire's, in Python)
# --------------------------------------------------------------------------------------


class DecodeError(Exception):
    """A sample from the world that does not decode (rejected and counted, never read as
    some default)."""


def write_user_block(words: ctypes.Array, data: bytes) -> None:
    """Stores a user block in the four f64 words of ``WireRadio.data``: word k holds the
    bits of bytes 8k..8k+8 read little-endian (``swarm_wire::user_words``), written as
    integers so that no float conversion can touch them."""
    block = bytes(data).ljust(USER_PAYLOAD_MAX, b"\0")
    bits = (ctypes.c_uint64 * 4).from_address(ctypes.addressof(words))
    for k in range(4):
        bits[k] = int.from_bytes(block[8 * k : 8 * k + 8], "little")


def read_user_block(words: ctypes.Array) -> bytes:
    """The inverse of :func:`write_user_block`, bit for bit (``swarm_wire::user_bytes``)."""
    bits = (ctypes.c_uint64 * 4).from_address(ctypes.addressof(words))
    return b"".join(bits[k].to_bytes(8, "little") for k in range(4))


def decode_payload(w: WireRadio) -> Payload:
    """``swarm_wire::decode_payload``: the payload of a wire message."""
    kind = w.kind
    d = w.data
    if kind == RADIO_UAV_BEACON:
        return UavBeacon(d[0], d[1], w.flag != 0)
    if kind == RADIO_UGV_STATUS:
        try:
            phase = Phase(w.flag)
        except ValueError:
            raise DecodeError(f"unknown mission phase {w.flag}") from None
        return UgvStatus(d[0], d[1], d[2], d[3], phase)
    if kind == RADIO_USER:
        return User(w.flag, read_user_block(d))
    raise DecodeError(f"unknown radio payload kind {kind}")


def encode_payload_into(w: WireRadio, sender: int, p: Payload) -> None:
    """``swarm_wire::encode_payload(sender, 0, 0, p)``, written in place into ``w``
    (every field, padding included: the memory is a fresh loan)."""
    w.sender = sender
    w.sent_s = 0.0
    w.delivered_s = 0.0
    w._pad = 0
    if isinstance(p, UavBeacon):
        w.kind = RADIO_UAV_BEACON
        w.data[:] = (p.vl_x_m, p.vl_y_m, 0.0, 0.0)
        w.flag = 1 if p.on_target else 0
    elif isinstance(p, UgvStatus):
        w.kind = RADIO_UGV_STATUS
        w.data[:] = (p.x_m, p.y_m, p.vx_mps, p.vy_mps)
        w.flag = int(Phase(p.phase))
    elif isinstance(p, User):
        w.kind = RADIO_USER
        write_user_block(w.data, p.data)
        w.flag = p.tag
    else:
        raise TypeError(f"not a radio payload (UavBeacon, UgvStatus, User): {p!r}")


def decode_own(h: InHeader) -> OwnState:
    """The own state of an input header (``swarm_wire::decode_input``'s first part)."""
    s = h.state
    if h.kind == KIND_UGV:
        return UgvState(s[0], s[1], s[2])
    if h.kind == KIND_UAV:
        return UavState((s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8]), (s[9], s[10], s[11]))
    raise DecodeError(f"unknown body kind {h.kind} (expected {KIND_UAV} = UAV or {KIND_UGV} = UGV)")


def decode_inbox(
    h: InHeader, refs: Sequence[WireRef], frame: Sequence[WireRadio] | None
) -> tuple[list[Message], int, str | None]:
    """The inbox of an input: its references resolved against the frame of the same tick
    (None: there is none), as ``swarm_wire::decode_input`` does. Returns the messages,
    how many entries were lost, and why the first was."""
    said = h.n_inbox
    n = min(said, len(refs))
    lost = said - n
    first = f"the header counts {said} entries, the sample holds {len(refs)}" if lost else None
    inbox: list[Message] = []
    if n == 0:
        return inbox, lost, first
    if frame is None:
        return inbox, lost + n, first or "the radio frame of the tick is missing"
    for k in range(n):
        r = refs[k]
        i = r.frame_index
        if i >= len(frame):
            lost += 1
            first = first or f"inbox reference {i} points outside the tick's frame of {len(frame)} messages"
            continue
        w = frame[i]
        try:
            p = decode_payload(w)
        except DecodeError as e:
            lost += 1
            first = first or str(e)
            continue
        inbox.append(Message(w.sender & 0xFFFF, w.sent_s, r.delivered_s, p))
    return inbox, lost, first


# --------------------------------------------------------------------------------------
# The command line (VehicleArgs::to_args of crates/swarm-supervisor/src/child.rs)
# --------------------------------------------------------------------------------------


def _seconds(v: str) -> float:
    try:
        s = float(v.strip())
    except ValueError:
        s = math.nan
    if not (math.isfinite(s) and 0.0 < s <= 86_400.0):
        raise argparse.ArgumentTypeError(f"`{v}`: expected seconds, more than 0 and at most 86400")
    return s


def _spin_micros(v: str) -> int:
    if not v.strip().isdigit() or int(v) > 1_000_000:
        raise argparse.ArgumentTypeError(f"`{v}`: expected µs, 0 to 1000000")
    return int(v)


def parse_vehicle_name(v: str) -> tuple[str, int]:
    """``uav-0`` / ``ugv-k`` → (canonical name, dense index)."""
    if v in ("uav-0", "uav"):
        return "uav-0", 0
    if v.startswith("ugv-") and v[4:].isdigit() and int(v[4:]) < 0xFFFF:
        k = int(v[4:])
        return f"ugv-{k}", k + 1
    raise ValueError(f"`{v}` is not a vehicle name (uav-0, ugv-0, ugv-1, …)")


def _vehicle_name(v: str) -> tuple[str, int]:
    try:
        return parse_vehicle_name(v)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parses ``vehicle NAME …`` (the arguments the supervisor gives; the prefix from
    ``--prefix`` or ``SWARM_PREFIX``)."""
    p = argparse.ArgumentParser(description="A swarm vehicle process with a Python controller (started by `swarm run`)")
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("vehicle", help="one vehicle process of a run")
    v.add_argument("name", type=_vehicle_name, help="the vehicle: uav-0, ugv-0, ugv-1, …")
    # (the supervisor gives the prefix in the environment: a command line is anyone's to read)
    v.add_argument(
        "--prefix",
        default=os.environ.get("SWARM_PREFIX"),
        help="the run's iceoryx2 prefix (default: $SWARM_PREFIX)",
    )
    v.add_argument("--scenario", type=Path, help="the scenario (the run directory's scenario.toml)")
    v.add_argument("--mode", choices=["lockstep", "realtime"], default="lockstep", help="timing mode")
    v.add_argument("--world-pid", type=int, help="the world's pid: exit when it is gone")
    v.add_argument("--connect-timeout-s", type=_seconds, default=3.0, help="seconds to look for the world's services")
    v.add_argument("--rejoin", action="store_true", help="a restart: build the controller on the first input")
    v.add_argument("--run-dir", type=Path, help="the run directory (default: the scenario's)")
    v.add_argument("--spin-us", type=_spin_micros, default=0, help="accepted, ignored")
    for f in ("--profile", "--trace", "--live"):
        v.add_argument(f, action="store_true", help="accepted, ignored")
    args = p.parse_args(argv)
    if args.command == "vehicle" and not args.prefix:
        p.error("the run's iceoryx2 prefix: neither --prefix nor SWARM_PREFIX is given")
    return args


# --------------------------------------------------------------------------------------
# iceoryx2 plumbing (swarm_ipc's, in Python)
# --------------------------------------------------------------------------------------

#: How often the services are looked for again while the world creates them (s).
RETRY_S = 0.020
#: Lockstep: the longest a wait on the input event blocks before the vehicle looks at
#: its shutdown flag and the world's pid again (``timeouts::VEHICLE_WAIT``).
VEHICLE_WAIT = iox2.Duration.from_millis(200)


class VehicleError(Exception):
    """Why a vehicle process stops with exit status 1 (said on stderr)."""


def root_path() -> Path:
    """This user's root of every run's iceoryx2 files (``swarm_ipc::cleanup::root_path``)."""
    return Path(f"/dev/shm/swarm-{os.getuid()}")


def run_config(prefix: str, run_dir: Path | None) -> iox2.config.Config:
    """The run's iceoryx2 configuration: the file the supervisor wrote,
    ``<run dir>/config/iceoryx2.toml``, when there is one (its prefix must be the run's);
    else ``swarm_ipc::config(prefix)`` rebuilt: the defaults with the run's prefix, no
    scans for dead nodes, and the root of runs as root path."""
    file = run_dir / "config" / "iceoryx2.toml" if run_dir is not None else None
    if file is not None and file.is_file():
        cfg = iox2.config.from_file(iox2.FilePath.new(str(file)))
        got = cfg.global_cfg.prefix.to_string()
        if got != prefix:
            raise VehicleError(f"{file} is the iceoryx2 config of prefix `{got}`, not of this run's `{prefix}`")
        return cfg
    cfg = iox2.config.default()
    g = cfg.global_cfg
    g.prefix = iox2.FileName.new(prefix)
    g.node.cleanup_dead_nodes_on_creation = False
    g.service.cleanup_dead_nodes_on_open = False
    root = root_path()
    try:
        st = os.lstat(root)
    except OSError as e:
        raise VehicleError(f"the run's directory {root}: {e.strerror} (no run of this user is going on)") from None
    if not (stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid() and st.st_mode & 0o077 == 0):
        raise VehicleError(f"the run's directory {root}: not a directory of this user with mode 0700")
    g.root_path = iox2.Path.new(f"{root}/")
    return cfg


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _set_process_name(name: str) -> None:
    """The name ``ps`` shows (``swarm_ipc::set_process_name``); best effort."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0)  # PR_SET_NAME
    except (OSError, AttributeError):
        pass


class _Ports:
    """The vehicle's ports of the run's services."""

    def __init__(
        self, node: iox2.Node, index: int, n_vehicles: int, timeout_s: float, prefix: str, stopping: Callable[[], bool]
    ):
        in_name = input_service(index)
        t0 = time.monotonic()
        while True:
            got = self._open(node, in_name, output_service(index))
            if got is not None:
                break
            waited = time.monotonic() - t0
            if waited >= timeout_s or stopping():
                raise VehicleError(
                    f"no world is running for this run (iceoryx2 prefix `{prefix}`): "
                    f"service `{in_name}` does not exist after {waited:.1f} s"
                )
            time.sleep(RETRY_S)
        in_service, in_event, out_service, out_event, frame_service = got
        self.subscriber = in_service.subscriber_builder().create()
        self.listener = in_event.listener_builder().create()
        self.frames = frame_service.subscriber_builder().buffer_size(FRAME_BUFFER).create()
        self.capacity = radio_capacity(n_vehicles)
        self.publisher = out_service.publisher_builder().initial_max_slice_len(self.capacity).create()
        self.notifier = out_event.notifier_builder().create()

    @staticmethod
    def _open(node: iox2.Node, in_name: str, out_name: str) -> tuple | None:
        """Every service, or None while the world has not created them all."""

        def slices(name: str, item: type, header: type) -> Any:
            return (
                node.service_builder(iox2.ServiceName.new(name))
                .publish_subscribe(iox2.Slice[item])
                .user_header(header)
                .open()
            )

        def event(name: str) -> Any:
            return node.service_builder(iox2.ServiceName.new(name)).event().open()

        try:
            return (
                slices(in_name, WireRef, InHeader),
                event(in_name),
                slices(out_name, WireRadio, OutHeader),
                event(OUTPUT_SERVICE),
                slices(FRAME_SERVICE, WireRadio, FrameHeader),
            )
        except (iox2.PublishSubscribeOpenError, iox2.EventOpenError):
            return None


class Vehicle:
    """One vehicle process: its controller, its ports, the radio frame it holds."""

    def __init__(self, args: argparse.Namespace, factory: Factory):
        self.name, self.index = args.name
        self.token = parse_token(os.environ.get(TOKEN_ENV))
        self.mode = args.mode
        self.world_pid: int | None = args.world_pid
        self.factory = factory
        self.stopping = False
        if args.scenario is None:
            raise VehicleError("a Python vehicle needs --scenario (the supervisor always gives it)")
        with open(args.scenario, "rb") as f:
            self.scenario = tomllib.load(f)
        n_ugvs = len(self.scenario.get("ugvs", []))
        if self.index > n_ugvs:
            raise VehicleError(f"the scenario has only {n_ugvs} UGVs")
        self.n_vehicles = n_ugvs + 1
        rate = self.scenario.get("time", {}).get("control_rate_hz", 50.0)
        self.dt_s = 1.0 / rate
        # the run directory, where the supervisor wrote the run's iceoryx2 config
        self.run_dir = args.scenario.resolve().parent
        self.prefix: str = args.prefix
        self.connect_timeout_s: float = args.connect_timeout_s
        self.rejoin: bool = args.rejoin
        self.controller: Controller | None = None
        # the frame of the latest tick read (inputs refer to the frame of their own tick)
        self.frame: Any = None
        self.frame_tick = 0
        self.frame_view: Sequence[WireRadio] = ()
        self.inbox_lost = 0
        self.bad_inputs = 0

    def _params(self) -> dict[str, Any]:
        c = self.scenario.get("controllers", {})
        entry = c.get(self.name)
        if entry is None:
            entry = c.get("uav" if self.index == 0 else "ugv", {})
        return dict(entry.get("params", {}))

    def _build(self, t0_s: float, own: OwnState | None) -> Controller:
        ctx = Context(
            name=self.name,
            index=self.index,
            ugv=None if self.index == 0 else self.index - 1,
            scenario=self.scenario,
            params=self._params(),
            dt_s=self.dt_s,
            mode=self.mode,
            t0_s=t0_s,
            own=own,
        )
        return self.factory(ctx)

    # -- the loop -----------------------------------------------------------------------

    def run(self) -> int:
        """Runs until the world stops the vehicle (0), or raises."""
        # built now, so that a controller that cannot be built fails before the world
        # waits for it; a rejoining one waits for its body's state
        if not self.rejoin:
            self.controller = self._build(0.0, None)
        iox2.set_log_level(iox2.LogLevel.Error)
        cfg = run_config(self.prefix, self.run_dir)
        node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(self.name))
            .config(cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        if self.rejoin:
            # the crashed predecessor's ports still hold its places in the services
            node.try_cleanup_dead_nodes()
        ports = _Ports(node, self.index, self.n_vehicles, self.connect_timeout_s, self.prefix, lambda: self.stopping)
        try:
            return self._loop(ports)
        finally:
            self._release_frame()

    def _loop(self, ports: _Ports) -> int:
        self._send(ports, TICK_HELLO, None, ())
        while True:
            if self.stopping:
                return 0
            stop = False
            try:
                activations = ports.listener.timed_wait(VEHICLE_WAIT)
            except iox2.ListenerWaitError as e:
                if "InterruptSignal" not in str(e):
                    raise
                # a signal interrupted the wait: the flag is looked at below
                activations = []
            for a in activations:
                stop |= a.id.as_value == EVENT_STOP
            # drain every sample: lockstep answers each; realtime merges them (the latest
            # state, every inbox message) into one step
            pending: Input | None = None
            while True:
                sample = ports.subscriber.receive()
                if sample is None:
                    break
                inp = self._decode(ports, sample)
                if inp is None:
                    continue
                if self.mode == "lockstep":
                    self._answer(ports, inp)
                elif pending is None:
                    pending = inp
                else:
                    pending = Input(inp.tick, inp.t_s, inp.own, pending.inbox + inp.inbox)
            if pending is not None:
                self._answer(ports, pending)
            if stop or self.stopping:
                return 0
            if self.world_pid is not None and not _alive(self.world_pid):
                raise VehicleError(f"the world process (pid {self.world_pid}) is gone")

    def _decode(self, ports: _Ports, sample: Any) -> Input | None:
        """An input sample read in place and released; None when it does not decode."""
        try:
            h = InHeader.from_address(sample.user_header_ptr)
            n_refs = sample.header.number_of_elements
            refs = (WireRef * n_refs).from_address(sample.payload_ptr) if n_refs else ()
            try:
                own = decode_own(h)
            except DecodeError as e:
                # (an input this vehicle cannot read is no step: the world records the
                # missed answer)
                self.bad_inputs += 1
                if self.bad_inputs == 1:
                    print(f"{self.name}: the input of tick {h.tick} does not decode: {e}", file=sys.stderr)
                return None
            if h.n_inbox == 0:
                frame: Sequence[WireRadio] | None = ()
            elif self._frame_for(ports, h.tick):
                frame = self.frame_view
            else:
                frame = None
            inbox, lost, why = decode_inbox(h, refs, frame)
            if lost:
                self.inbox_lost += lost
                if self.inbox_lost == lost:
                    print(
                        f"{self.name}: {lost} messages of the inbox of tick {h.tick} are lost ({why})", file=sys.stderr
                    )
            return Input(h.tick, h.t_s, own, inbox)
        finally:
            sample.delete()

    def _frame_for(self, ports: _Ports, tick: int) -> bool:
        """Makes the held frame the radio frame of ``tick``, reading frames up to it
        (older ones are released, a newer one is kept for a later input). False when
        there is none for ``tick``."""
        while True:
            if self.frame is not None:
                if self.frame_tick == tick:
                    return True
                if self.frame_tick > tick:
                    return False
            # one frame borrowed at a time
            self._release_frame()
            f = ports.frames.receive()
            if f is None:
                return False
            n = f.header.number_of_elements
            self.frame = f
            self.frame_tick = FrameHeader.from_address(f.user_header_ptr).tick
            self.frame_view = (WireRadio * n).from_address(f.payload_ptr) if n else ()

    def _release_frame(self) -> None:
        if self.frame is not None:
            self.frame_view = ()
            self.frame.delete()
            self.frame = None

    def _answer(self, ports: _Ports, inp: Input) -> None:
        """One control step on ``inp`` and its answer to the world."""
        if self.controller is None:
            self.controller = self._build(inp.t_s, inp.own)
        out = self.controller.step(inp)
        if not isinstance(out, Output):
            raise TypeError(f"{type(self.controller).__name__}.step returned {out!r}, not a swarm_vehicle.Output")
        self._send(ports, inp.tick, inp.own, out)

    def _send(self, ports: _Ports, tick: int, own: OwnState | None, out: Any) -> None:
        """Loans a reply, writes it in place (``swarm_wire::encode_output_header`` and
        ``encode_payload``), sends it and notifies the world. ``own`` None: the hello."""
        outbox: Sequence[Payload] = () if own is None else out.outbox
        if len(outbox) > ports.capacity:
            raise ValueError(
                f"{len(outbox)} radio messages in one step, more than the {ports.capacity} an outbox holds"
            )
        sample = ports.publisher.loan_slice_uninit(len(outbox))
        h = OutHeader.from_address(sample.user_header_ptr)
        h.tick = tick
        h.sent_mono_ns = time.monotonic_ns()
        h.vehicle = self.index
        h.n_outbox = len(outbox)
        h.flags = 0  # events, not the futex barrier (swarm_wire::HELLO_BARRIER)
        if own is None:
            h.kind = 0
            h.command[:] = (0.0, 0.0, 0.0, 0.0)
            h.token[:] = self.token
        else:
            h.kind, h.command[:] = _command(own, out.command)
            h.token[:] = (0, 0)
        if outbox:
            slots = (WireRadio * len(outbox)).from_address(sample.payload_ptr)
            for k, p in enumerate(outbox):
                encode_payload_into(slots[k], self.index, p)
        sample.assume_init().send()
        ports.notifier.notify()


def _command(own: OwnState, command: Sequence[float]) -> tuple[int, tuple[float, float, float, float]]:
    """The command's body kind and its four words (``encode_output_header``)."""
    c = tuple(float(x) for x in command)
    if isinstance(own, UgvState):
        if len(c) != 2:
            raise ValueError(f"a UGV's command is (u1_mps, u2_radps), got {command!r}")
        return KIND_UGV, (c[0], c[1], 0.0, 0.0)
    if len(c) != 4:
        raise ValueError(f"the UAV's command is four rotor speeds (rad/s), got {command!r}")
    return KIND_UAV, (c[0], c[1], c[2], c[3])


def run(factory: Factory, argv: Sequence[str] | None = None) -> int:
    """Runs one vehicle process whose controller ``factory`` builds, on the command line
    ``argv`` (default: ``sys.argv[1:]``). Returns the exit status: 0 when the world
    stopped the vehicle or SIGTERM came, 1 (said on stderr) when it cannot connect or the
    world is gone. Exceptions of the controller propagate."""
    args = parse_args(argv)
    name = args.name[0]
    _set_process_name(name)
    try:
        vehicle = Vehicle(args, factory)
    except (VehicleError, OSError, tomllib.TOMLDecodeError) as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 1

    def on_term(_sig: int, _frame: Any) -> None:
        vehicle.stopping = True

    signal.signal(signal.SIGTERM, on_term)
    # SIGINT from a terminal reaches the whole process group: the supervisor decides
    signal.signal(signal.SIGINT, lambda _s, _f: None)
    try:
        return vehicle.run()
    except VehicleError as e:
        print(f"{name}: {e}", file=sys.stderr)
        return 1


def main(factory: Factory, argv: Sequence[str] | None = None) -> None:
    """The whole ``main`` of a Python vehicle: :func:`run`, then exit with its status."""
    sys.exit(run(factory, argv))
