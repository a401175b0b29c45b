"""goto-slot in Python: the Rust example controller examples/goto-slot/src/lib.rs, ported
line by line onto swarm_vehicle (the same arithmetic in the same order, so that a
lockstep run gives the Rust controller's trajectories bit for bit).

Each UGV waits for the UAV to say it hovers on T, then the UGVs agree by consensus on the
rotation θ of n evenly spaced slots on the circle of d_T around T, UGV k taking slot
θ + 2πk/n: every UGV broadcasts its estimate of θ in a user radio message (tag
``TAG_THETA``, the f64 little-endian in the first 8 bytes) and replaces it with the
circular mean of its own and the latest it heard from each neighbour. Meanwhile it drives
to its slot (turn towards it, forward speed ∝ distance), turns to face T and reports
itself parked in the thesis's status message, which the world reads for the success
figures. Swarm's collision governor (rule 2 of ``swarm_model::avoidance``, ported below)
slows it down in front of its neighbours.

Deterministic: no clock, no randomness; its output depends on its inputs only.

Parameters (``[controllers.ugv.params]``): ``gain`` (1/s, default 0.8), ``speed_mps``
(default 0.4), and ``raise_at_s`` (a test hook: the vehicle's first process raises an
exception at that sim time, a restarted one does not, so that the scenario's restart
policy can be seen at work).

Run it with configs/controllers/python-goto-slot.toml (after ``bash scripts/python-env.sh``)::

    swarm run configs/controllers/python-goto-slot.toml
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

# swarm's package (python/: `pip install ./python`, as scripts/python-env.sh does)
import swarm_vehicle as sv

#: The tag of the θ consensus message.
TAG_THETA = 0x7E7A
#: Rule 2's rate (1/s) at which the gap to a body inside the stop gap may close
#: (``swarm_model::avoidance::BARRIER_RATE_HZ``).
BARRIER_RATE_HZ = 1.0
KNOWN_PARAMS = ("gain", "speed_mps", "raise_at_s")


def wrap_pi(a: float) -> float:
    """An angle wrapped into (−π, π] (``swarm_model::wrap_pi``: fmod, as Rust's ``%``)."""
    r = math.fmod(a, math.tau)
    if r <= -math.pi:
        r += math.tau
    elif r > math.pi:
        r -= math.tau
    return r


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def norm(x: float, y: float) -> float:
    """nalgebra's ``norm`` of a 2-vector: the root of x·x + y·y."""
    return math.sqrt(x * x + y * y)


@dataclass(frozen=True)
class Avoidance:
    """The governor's parameters (``[ugv.agent.avoidance]``)."""

    sector_half_angle_rad: float
    stop_gap_m: float
    slow_gap_m: float


def govern_speed(
    px: float,
    py: float,
    heading_rad: float,
    speed: float,
    radius_m: float,
    bodies: list[tuple[float, float, float]],
    a: Avoidance,
) -> float:
    """Rule 2 of swarm's collision governor (``avoidance::govern_speed``) for a motion of
    ``speed`` (signed) along ``heading_rad`` from (px, py) among ``bodies`` ((x, y,
    radius) each): the governed speed."""
    if speed == 0.0:
        return 0.0
    sign = 1.0 if speed > 0.0 else -1.0
    dx, dy = math.cos(heading_rad) * sign, math.sin(heading_rad) * sign
    factor = 1.0
    for bx, by, b_radius in bodies:
        rx, ry = bx - px, by - py
        dist = norm(rx, ry)
        if dist < 1e-9:
            continue
        gap = dist - radius_m - b_radius
        cos = (rx * dx + ry * dy) / dist
        if cos <= 0.0:
            continue
        if gap <= a.stop_gap_m:
            # inside the stop gap the approach speed is held to BARRIER_RATE × (gap −
            # stop_gap / 2): head-on a stop short of half the stop gap
            allowed = max(BARRIER_RATE_HZ * (gap - 0.5 * a.stop_gap_m), 0.0)
            f = min(allowed / (abs(speed) * cos), 1.0)
            if f < factor:
                factor = f
            continue
        if cos >= math.cos(a.sector_half_angle_rad) and gap < a.slow_gap_m:
            f = (gap - a.stop_gap_m) / (a.slow_gap_m - a.stop_gap_m)
            if f < factor:
                factor = f
    return speed * clamp(factor, 0.0, 1.0)


def theta_message(theta: float) -> sv.User:
    return sv.User(TAG_THETA, struct.pack("<d", theta))


class GotoSlot:
    """The controller of one UGV."""

    def __init__(self, ctx: sv.Context):
        if ctx.ugv is None:
            raise ValueError("goto-slot drives UGVs only")
        payload_bytes = ctx.get("radio.user_payload_bytes")
        if payload_bytes < 8:
            raise ValueError(
                f"needs radio.user_payload_bytes ≥ 8 for its consensus message, the scenario has {payload_bytes}"
            )
        unknown = [k for k in ctx.params if k not in KNOWN_PARAMS]
        if unknown:
            raise ValueError(f"unknown parameter `{unknown[0]}` (known: {', '.join(KNOWN_PARAMS)})")

        def param(name: str, default: float) -> float:
            v = ctx.params.get(name, default)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0.0 < v <= 1e4
            if not ok:
                raise ValueError(f"parameter `{name}` must be a number in (0, 1e4], got {v!r}")
            return float(v)

        self.k = ctx.ugv
        self.n = ctx.n_ugvs
        self.d_t_m = float(ctx.get("target.d_t_m"))
        self.radius_m = float(ctx.get("ugv.body.radius_m"))
        self.max_turn_radps = float(ctx.get("ugv.body.max_turn_radps"))
        self.gain = param("gain", 0.8)
        self.speed_mps = min(param("speed_mps", 0.4), float(ctx.get("ugv.body.max_speed_mps")))
        av = ctx.get("ugv.agent.avoidance")
        self.avoidance = Avoidance(float(av["sector_half_angle_rad"]), float(av["stop_gap_m"]), float(av["slow_gap_m"]))
        # the hook fires in the vehicle's first process only, not after a restart
        self.raise_at_s: float | None = (
            param("raise_at_s", 1.0) if "raise_at_s" in ctx.params and ctx.own is None else None
        )
        self.target: tuple[float, float] | None = None
        self.theta: float | None = None
        # the latest θ heard from each UGV (by UGV index) and when it was sent
        self.heard: list[tuple[float, float] | None] = [None] * self.n
        # the latest position heard from each UGV
        self.neighbours: list[tuple[float, float] | None] = [None] * self.n
        self.next_send_s = 0.0

    def step(self, inp: sv.Input) -> sv.Output:
        if self.raise_at_s is not None and inp.t_s >= self.raise_at_s:
            raise RuntimeError(f"goto-slot: raise_at_s reached at t = {inp.t_s} s (test hook)")
        own = inp.own
        if not isinstance(own, sv.UgvState):
            return sv.Output(command=(0.0, 0.0))
        for d in inp.inbox:
            frm = d.sender
            p = d.payload
            if isinstance(p, sv.UavBeacon):
                if p.on_target and self.target is None:
                    self.target = (p.vl_x_m, p.vl_y_m)
            elif isinstance(p, sv.User):
                if p.tag == TAG_THETA and 1 <= frm <= self.n:
                    (th,) = struct.unpack_from("<d", p.data)
                    prev = self.heard[frm - 1]
                    newer = prev is None or d.sent_s >= prev[1]
                    if math.isfinite(th) and newer:
                        self.heard[frm - 1] = (th, d.sent_s)
            elif isinstance(p, sv.UgvStatus):
                if 1 <= frm <= self.n:
                    self.neighbours[frm - 1] = (p.x_m, p.y_m)
        mx, my = own.x_m, own.y_m
        outbox: list[sv.Payload] = []
        if self.target is None:
            return sv.Output(command=(0.0, 0.0), outbox=outbox)
        tx, ty = self.target
        step = math.tau / self.n
        # consensus on θ: the circular mean of own estimate and every neighbour's latest
        own_guess = math.atan2(my - ty, mx - tx) - step * self.k
        mine = self.theta if self.theta is not None else own_guess
        sx, sy = math.cos(mine), math.sin(mine)
        for j, h in enumerate(self.heard):
            if j != self.k and h is not None:
                sx += math.cos(h[0])
                sy += math.sin(h[0])
        theta = math.atan2(sy, sx)
        self.theta = theta
        slot_a = theta + step * self.k
        slot_x = tx + self.d_t_m * math.cos(slot_a)
        slot_y = ty + self.d_t_m * math.sin(slot_a)
        to_x, to_y = slot_x - mx, slot_y - my
        dist = norm(to_x, to_y)
        face = math.atan2(ty - slot_y, tx - slot_x)
        parked = dist < 0.02 and abs(wrap_pi(face - own.heading_rad)) < 0.02
        if dist > 0.01:
            along = math.atan2(to_y, to_x)
            e = wrap_pi(along - own.heading_rad)
            u1 = min(self.gain * dist, self.speed_mps) * max(math.cos(e), 0.0)
            u2 = clamp(2.0 * e, -self.max_turn_radps, self.max_turn_radps)
        else:
            u1 = 0.0
            u2 = clamp(2.0 * wrap_pi(face - own.heading_rad), -self.max_turn_radps, self.max_turn_radps)
        bodies = [(p[0], p[1], self.radius_m) for j, p in enumerate(self.neighbours) if j != self.k and p is not None]
        u1 = govern_speed(mx, my, own.heading_rad, u1, self.radius_m, bodies, self.avoidance)
        if inp.t_s + 1e-9 >= self.next_send_s:
            self.next_send_s = inp.t_s + 0.1
            outbox.append(theta_message(theta))
            outbox.append(
                sv.UgvStatus(
                    x_m=mx,
                    y_m=my,
                    vx_mps=math.cos(own.heading_rad) * u1,
                    vy_mps=math.sin(own.heading_rad) * u1,
                    phase=sv.Phase.PARKED if parked else sv.Phase.TO_SLOT,
                )
            )
        return sv.Output(command=(u1, u2), outbox=outbox)


if __name__ == "__main__":
    sv.main(GotoSlot)
