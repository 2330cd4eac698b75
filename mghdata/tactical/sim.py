"""A tactical air-combat simulator in the spirit of FIVE (paper ``001_…`` §3–§5), vectorised in numpy.

Every state array has a leading batch axis: ``B`` independent copies of one scenario step together,
so thousands of engagements cost little more than one. Entities (``E``) are aircraft (point-mass
3-D kinematics: speed, heading and altitude change at rate-limited rates) or ground units (a static
hull and a turret that slews). Missiles occupy fixed slots (``M``: one per round carried) and are
flown in sub-steps with lead pursuit under a lateral-acceleration limit.

One step (``cfg.dt_s``): orders are checked against the masks of the state they were given on;
self actions, launches (guns resolve at once), designations and datalink messages take effect;
entities move; missiles fly and fuse; damage is applied; sensors update every entity's tracks.
Damage has four levels, 0-3, and 3 destroys (paper §5.3). All randomness comes from one
``numpy.random.Generator`` handed to :meth:`TacticalSim.reset`, so a seed fixes an episode batch.

State (all numpy, leading axis B): kinematics ``pos`` (E, 3) ENU metres, ``vel``, ``speed``,
``heading`` (ENU yaw), ``turret``; ``damage`` 0-3 and ``alive``; emitters ``radar_on``/``jammer_on``,
``route_on`` + ``route_idx``; stores ``rounds`` (E, 2: radar weapon, IR weapon), ``chaff_left``,
``chaff_until``, ``next_fire``; tactical ``designated`` and datalink ``assigned``; every entity's
track table of every other (E, E): ``trk_t`` (time of last update), ``trk_pos``, ``trk_vel``,
``trk_heading``, ``radar_fresh``/``ir_fresh`` (own sensor this update), ``via_link``; RWR ``rwr_lock``,
``warn_count``/``warn_range``/``warn_bearing``; missile slots (M) ``m_active``, ``m_pos``, ``m_dir``,
``m_t``, ``m_target``, ``m_frac`` (launch range / max range, for the Pk table), ``m_unlocked``.

Models, in brief. Radar: on/off, range x target RCS factor (x ``jam_range_factor`` against a jamming
target), a field of view about the nose (a ground unit's hull), Pd = pd (1 - (R/Rmax)^4), 1 on the
designated target. IR: passive, always on, range x IR signature x an aspect factor (head-on
``ir_front_factor``, tail-on 1). Radar and jammer exclude each other (one nose aperture: a choice
that makes "turn on the jammer" cost the radar). Missiles fly at constant speed with lead pursuit
under ``max_g``, fuse within ``fuse_radius_m`` (closest approach inside each sub-step), and hit with
P = pk(launch range) x (1 - p_chaff if a chaff cloud is up) x (1 - p_jam if the target jams) for
radar guidance, pk alone for IR; semi-active ones need the launcher's lock. Guns (ZSU-23-4) fire
only with the turret laid inside the firing sector. A hit adds 1-3 damage levels (weapon table).

The figures of platforms and weapons live in ``platforms.yaml``; the constants of the models
themselves (chaff and jamming effects, aspect dependence, time step) in :class:`SimConfig`. The
paper gives none of them; each field says why it has the value it has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mghdata.tactical import actions as A
from mghdata.tactical.scenario import SIDES, Scenario, Weapon

UNKNOWN_T = -1e9
"""Track time of a never-seen (or dropped) track."""


@dataclass(frozen=True)
class SimConfig:
    dt_s: float = 1.0
    """Seconds per decision step. The paper's step is not given; 1 s makes its 250-step horizon a
    4-minute engagement, the span of a beyond-visual-range fight."""
    missile_substeps: int = 5
    """Missile integration steps per decision step (a 1200 m/s missile moves 240 m each)."""
    track_timeout_s: float = 30.0
    """A track not refreshed by a sensor or a message for this long is dropped (our choice)."""
    chaff_duration_s: float = 3.0
    """A chaff cloud decoys radar missiles fusing within this time of its release (our choice)."""
    p_chaff: float = 0.5
    """P(a radar missile is decoyed by chaff) while the cloud lasts (our choice; published chaff
    effectiveness against modern seekers ranges roughly 0.2-0.6)."""
    p_jam: float = 0.3
    """P(a radar missile is defeated by the target's self-protection jammer) (our choice)."""
    jam_range_factor: float = 0.5
    """A jamming target is detected by radar only within this fraction of the radar's range
    (burn-through; our choice)."""
    radar_pd_exponent: float = 4.0
    """Pd falls as 1 - (R / R_max)^k: the radar equation's R^-4 signal-to-noise law."""
    ir_front_factor: float = 0.4
    """IR detection range of an aircraft seen head-on, as a fraction of tail-on (hot exhaust behind);
    in between it varies as (1 - cos aspect) / 2. Our choice."""
    ir_pd: float = 0.95
    """P(detection) per step of a target inside the IR envelope."""
    sarh_grace_s: float = 2.0
    """A semi-active missile whose launcher has had no radar lock on its target for longer is lost."""
    waypoint_radius_m: float = 2000.0
    """A route waypoint counts as reached within this horizontal distance."""
    gravity_m_s2: float = 9.81


@dataclass
class StepResult:
    """What one step did, batched: the reward and done computations read only this."""

    damage_delta: np.ndarray
    """(B, E) damage levels each entity took this step."""
    inflicted: np.ndarray
    """(B, E, E) damage levels shooter [b, s] inflicted on target [b, :, t] this step."""
    destroyed: np.ndarray
    """(B, E) destroyed this step."""
    events: list[dict]
    """Launches, intercepts (hit or why not) and gun bursts, for logs and statistics."""


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angle(s) into (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


def steer(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, goal: np.ndarray, goal_speed: np.ndarray,
          turn_rate: np.ndarray, climb: np.ndarray, accel: np.ndarray, dt: float) -> np.ndarray:
    """Manoeuvre (..., 3) that flies toward ``goal`` (..., 3) at ``goal_speed``: saturating P-control.

    Used by the route autopilot and the rule-based behaviours, so both fly within the same limits.
    """
    d = goal - pos
    err = wrap(np.arctan2(d[..., 1], d[..., 0]) - heading)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.stack([np.clip((goal_speed - speed) / np.maximum(accel * dt, 1e-9), -1, 1),
                        np.clip(err / np.maximum(turn_rate * dt, 1e-9), -1, 1),
                        np.clip(d[..., 2] / np.maximum(climb * dt, 1e-9), -1, 1)], -1)
    return np.nan_to_num(out)


def pk_at(pk_table: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """P(hit) from (n, 5) tables at launch-range fractions (n,): linear between 0, 1/4, ..., 1."""
    x = np.clip(fraction, 0.0, 1.0) * 4.0
    i = np.minimum(np.floor(x).astype(np.int64), 3)
    f = x - i
    rows = np.arange(len(pk_table))
    return pk_table[rows, i] * (1 - f) + pk_table[rows, i + 1] * f


def damage_increment(probs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Damage levels (1-3) of hits from (n, 3) P(+1, +2, +3) tables and uniforms u (n,)."""
    cum = np.cumsum(probs, -1)
    return 1 + (u >= cum[:, 0]).astype(np.int64) + (u >= cum[:, 1]).astype(np.int64)


def rotate_towards(u: np.ndarray, d: np.ndarray, max_angle: np.ndarray) -> np.ndarray:
    """Unit vectors u turned toward unit vectors d by at most ``max_angle`` (slerp), batched."""
    cos = np.clip((u * d).sum(-1), -1.0, 1.0)
    angle = np.arccos(cos)
    # Exactly opposite: any perpendicular will do; nudge d off the singular case.
    opposite = angle > np.pi - 1e-6
    if opposite.any():
        d = d.copy()
        d[opposite] += np.array([0.0, 0.0, 1e-3])
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        angle = np.arccos(np.clip((u * d).sum(-1), -1.0, 1.0))
    frac = np.where(angle > 1e-9, np.minimum(1.0, max_angle / np.maximum(angle, 1e-12)), 1.0)
    sin = np.sin(angle)
    small = sin < 1e-9
    a = np.where(small, 1 - frac, np.sin((1 - frac) * angle) / np.where(small, 1, sin))
    b = np.where(small, frac, np.sin(frac * angle) / np.where(small, 1, sin))
    out = a[..., None] * u + b[..., None] * d
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


class TacticalSim:
    """``num_envs`` copies of one scenario, stepped together."""

    def __init__(self, scenario: Scenario, num_envs: int = 1, config: SimConfig | None = None,
                 random_start: bool = False) -> None:
        self.scenario, self.cfg, self.B, self.random_start = scenario, config or SimConfig(), num_envs, random_start
        ents = scenario.entities
        self.E = E = len(ents)
        self.names = [e.name for e in ents]
        self.side = np.array([SIDES.index(e.side) for e in ents])
        self.ground = np.array([e.platform.kind == "ground" for e in ents])
        self.intelligent = np.array([e.intelligent for e in ents])
        p = [e.platform for e in ents]
        self.vmin = np.array([x.speed_m_s[0] for x in p], float)
        self.vmax = np.array([x.speed_m_s[1] for x in p], float)
        self.cruise = np.array([x.cruise_m_s for x in p], float)
        self.accel = np.array([x.accel_m_s2 for x in p], float)
        self.turn = np.array([x.turn_rate_rad_s for x in p], float)
        self.gmax = np.array([x.max_g for x in p], float)
        self.climb_max = np.array([x.climb_m_s for x in p], float)
        self.hmin = np.array([x.altitude_m[0] for x in p], float)
        self.hmax = np.array([x.altitude_m[1] for x in p], float)
        self.rcs = np.array([x.rcs_factor for x in p], float)
        self.ir_sig = np.array([x.ir_signature for x in p], float)
        self.has_radar = np.array([x.radar is not None for x in p])
        self.radar_range = np.array([x.radar.range_m if x.radar else 0.0 for x in p])
        self.radar_half = np.array([x.radar.half_fov_rad if x.radar else 0.0 for x in p])
        self.radar_pd = np.array([x.radar.pd if x.radar else 0.0 for x in p])
        self.has_ir = np.array([x.ir is not None for x in p])
        self.ir_range = np.array([x.ir.range_m if x.ir else 0.0 for x in p])
        self.ir_half = np.array([x.ir.half_fov_rad if x.ir else 0.0 for x in p])
        self.has_jammer = np.array([x.jammer for x in p])
        self.chaff_max = np.array([x.chaff for x in p])
        self.slew = np.array([x.turret_slew_rad_s for x in p], float)
        self.sector_half = np.array([x.fire_sector_half_rad if x.kind == "ground" and x.radar else np.pi for x in p])
        self.sight_half = np.where(self.ground, np.where(self.has_radar, self.radar_half, np.pi), np.pi)
        """Half-angle of a ground unit's sight about its hull (pi: all round): scenario intel a rule may use."""

        # Weapons: table arrays over the distinct weapons, and for each entity its radar / IR slot.
        weapons: list[Weapon] = []
        self.w_idx = np.full((E, 2), -1)
        self.rounds_max = np.zeros((E, 2), dtype=np.int64)
        for e, plat in enumerate(p):
            for w, load in enumerate((plat.radar_weapon, plat.ir_weapon)):
                if load is None:
                    continue
                if load.weapon not in weapons:
                    weapons.append(load.weapon)
                self.w_idx[e, w] = weapons.index(load.weapon)
                self.rounds_max[e, w] = load.rounds
        self.weapons = weapons
        w = weapons or [None]
        g = self.cfg.gravity_m_s2
        self.w_range = np.array([x.max_range_m if x else 0.0 for x in w])
        self.w_min = np.array([x.min_range_m if x else 0.0 for x in w])
        self.w_speed = np.array([x.speed_m_s if x else 1.0 for x in w])
        self.w_tmax = np.array([x.max_flight_s if x else 0.0 for x in w])
        self.w_turn = np.array([g * x.max_g / max(x.speed_m_s, 1.0) if x else 0.0 for x in w])
        self.w_fuse = np.array([x.fuse_radius_m if x else 0.0 for x in w])
        self.w_pk = np.array([x.pk if x else (0.0,) * 5 for x in w])
        self.w_dmg = np.array([x.damage if x else (1.0, 0.0, 0.0) for x in w])
        self.w_interval = np.array([x.interval_s if x else 1.0 for x in w])
        self.w_gun = np.array([bool(x and x.kind == "gun") for x in w])
        self.w_radar = np.array([bool(x and x.guidance == "radar") for x in w])
        self.w_semi = np.array([bool(x and x.homing == "semi_active") for x in w])
        self.w_air = np.array([bool(x and x.targets in ("air", "any")) for x in w])
        self.w_surface = np.array([bool(x and x.targets in ("ground", "any")) for x in w])
        self.w_aim = np.array([x.aim_tolerance_rad if x else np.pi for x in w])

        # Missile slots: one per round of every missile (not gun) weapon, fixed per entity.
        owner, slot_w, base = [], [], np.full((E, 2), -1)
        for e in range(E):
            for k in range(2):
                wi = self.w_idx[e, k]
                if wi >= 0 and not self.w_gun[wi]:
                    base[e, k] = len(owner)
                    owner += [e] * int(self.rounds_max[e, k])
                    slot_w += [wi] * int(self.rounds_max[e, k])
        self.slot_owner, self.slot_w, self.slot_base = np.array(owner, int), np.array(slot_w, int), base
        self.M = len(owner)

        # Routes, padded to the longest.
        n_wp = max([len(e.route) for e in ents] + [1])
        self.route = np.zeros((E, n_wp, 3))
        self.route_len = np.array([len(e.route) for e in ents])
        for e, ent in enumerate(ents):
            if ent.route:
                pts = np.array(ent.route, float)
                self.route[e, :len(pts)] = pts
                self.route[e, len(pts):] = pts[-1]

        # Enemy and friend slots of every entity (the fire and message groups index these).
        def padded(lists: list[list[int]]) -> np.ndarray:
            width = max([len(x) for x in lists] + [1])
            return np.array([x + [-1] * (width - len(x)) for x in lists], dtype=np.int64)

        self.enemies = padded([[j for j in range(E) if self.side[j] != self.side[e]] for e in range(E)])
        self.friends = padded([[j for j in range(E) if self.side[j] == self.side[e] and j != e] for e in range(E)])
        self.enemy_slot = np.full((E, E), -1)
        self.friend_slot = np.full((E, E), -1)
        for e in range(E):
            for s, j in enumerate(self.enemies[e]):
                if j >= 0:
                    self.enemy_slot[e, j] = s
            for s, j in enumerate(self.friends[e]):
                if j >= 0:
                    self.friend_slot[e, j] = s
        self._allocate()
        self.rng = np.random.default_rng(0)

    # --- state --------------------------------------------------------------------------------------

    def _allocate(self) -> None:
        B, E, M = self.B, self.E, self.M
        self.t = np.zeros(B, dtype=np.int64)
        self.pos, self.vel = np.zeros((B, E, 3)), np.zeros((B, E, 3))
        self.speed, self.heading, self.turret = np.zeros((B, E)), np.zeros((B, E)), np.zeros((B, E))
        self.damage = np.zeros((B, E), dtype=np.int64)
        self.alive = np.ones((B, E), dtype=bool)
        self.radar_on, self.jammer_on, self.route_on = (np.zeros((B, E), dtype=bool) for _ in range(3))
        self.chaff_left = np.zeros((B, E), dtype=np.int64)
        self.chaff_until = np.full((B, E), -1.0)
        self.rounds = np.zeros((B, E, 2), dtype=np.int64)
        self.next_fire = np.zeros((B, E, 2))
        self.route_idx = np.zeros((B, E), dtype=np.int64)
        self.designated, self.assigned = np.full((B, E), -1), np.full((B, E), -1)
        self.assigned_t = np.full((B, E), UNKNOWN_T)
        self.trk_t = np.full((B, E, E), UNKNOWN_T)
        self.trk_pos, self.trk_vel = np.zeros((B, E, E, 3)), np.zeros((B, E, E, 3))
        self.trk_heading = np.zeros((B, E, E))
        self.radar_fresh, self.ir_fresh, self.via_link = (np.zeros((B, E, E), dtype=bool) for _ in range(3))
        self.dist, self.bearing = np.zeros((B, E, E)), np.zeros((B, E, E))
        self.rwr_lock = np.zeros((B, E), dtype=bool)
        self.warn_count = np.zeros((B, E), dtype=np.int64)
        self.warn_range, self.warn_bearing = np.full((B, E), np.inf), np.zeros((B, E))
        self.m_active = np.zeros((B, M), dtype=bool)
        self.m_pos, self.m_dir = np.zeros((B, M, 3)), np.zeros((B, M, 3))
        self.m_t, self.m_frac, self.m_unlocked = np.zeros((B, M)), np.zeros((B, M)), np.zeros((B, M))
        self.m_target = np.zeros((B, M), dtype=np.int64)

    @property
    def now(self) -> np.ndarray:
        """Simulation time (B,) in seconds."""
        return self.t * self.cfg.dt_s

    def reset(self, rng: np.random.Generator | None = None, which: np.ndarray | None = None) -> None:
        """Put scenarios (all, or where ``which`` (B,) is true) at their start; ``rng`` replaces the generator."""
        if rng is not None:
            self.rng = rng
        w = np.ones(self.B, dtype=bool) if which is None else np.asarray(which, dtype=bool)
        ents = self.scenario.entities
        start = np.array([[e.start.x, e.start.y, e.start.alt, e.start.heading, e.start.speed] for e in ents])
        pos = np.broadcast_to(start[None, :, :3], (self.B, self.E, 3)).copy()
        heading = np.broadcast_to(start[None, :, 3], (self.B, self.E)).copy()
        if self.random_start:
            r = self.scenario.randomise
            noise = self.rng.uniform(-1.0, 1.0, (self.B, self.E, 4))
            air = ~self.ground
            pos[..., 0] += noise[..., 0] * r.position_m
            pos[..., 1] += noise[..., 1] * r.position_m
            pos[..., 2] += np.where(air, noise[..., 2] * r.altitude_m, 0)
            heading = wrap(heading + noise[..., 3] * r.heading_rad)
            pos[..., 2] = np.where(air, np.clip(pos[..., 2], self.hmin, self.hmax), 0.0)
        speed = np.where(self.ground, 0.0, np.clip(start[:, 4], self.vmin, self.vmax))

        def put(arr: np.ndarray, value: np.ndarray | float) -> None:
            arr[w] = np.broadcast_to(value, arr.shape)[w]

        put(self.t, 0)
        put(self.pos, pos)
        put(self.heading, heading)
        put(self.turret, heading)
        put(self.speed, speed)
        vel = np.stack([speed * np.cos(heading), speed * np.sin(heading), np.zeros_like(heading)], -1)
        put(self.vel, vel)
        put(self.damage, 0)
        put(self.alive, True)
        radar_on = np.array([e.start.radar for e in ents]) & self.has_radar
        put(self.radar_on, radar_on)
        put(self.jammer_on, np.array([e.start.jammer for e in ents]) & self.has_jammer & ~radar_on)  # one or other
        put(self.route_on, np.array([e.start.route for e in ents]) & (self.route_len > 0))
        put(self.chaff_left, self.chaff_max)
        put(self.chaff_until, -1.0)
        put(self.rounds, self.rounds_max)
        put(self.next_fire, 0.0)
        put(self.route_idx, 0)
        for arr, value in ((self.designated, -1), (self.assigned, -1), (self.assigned_t, UNKNOWN_T),
                           (self.trk_t, UNKNOWN_T), (self.trk_pos, 0.0), (self.trk_vel, 0.0), (self.trk_heading, 0.0),
                           (self.radar_fresh, False), (self.ir_fresh, False), (self.via_link, False),
                           (self.m_active, False), (self.m_t, 0.0)):
            put(arr, value)
        self._sense(None if which is None else w)

    # --- one step -----------------------------------------------------------------------------------

    def step(self, manoeuvre: np.ndarray, self_id: np.ndarray, fire: np.ndarray, message: np.ndarray) -> StepResult:
        """Advance every scenario one step; orders are (B, E, 3) floats and three (B, E) group ids.

        Orders are checked against the masks of the last sensing update (the state the entities saw).
        """
        masks = self._masks
        damage0, alive0 = self.damage.copy(), self.alive.copy()
        self._inflicted = np.zeros((self.B, self.E, self.E), dtype=np.int64)
        self._events: list[dict] = []
        self._apply_self(np.asarray(self_id, dtype=np.int64), masks[0])
        self._apply_fire(np.asarray(fire, dtype=np.int64), masks[1])
        self._apply_messages(np.asarray(message, dtype=np.int64), masks[2])
        old_pos = self.pos.copy()
        self._move(np.asarray(manoeuvre, dtype=float))
        self._fly_missiles(old_pos)
        self.t += 1
        self._sense()
        return StepResult(self.damage - damage0, self._inflicted, alive0 & ~self.alive, self._events)

    def _apply_self(self, a: np.ndarray, mask: np.ndarray) -> None:
        ok = np.take_along_axis(mask, np.clip(a, 0, A.N_SELF - 1)[..., None], -1)[..., 0] & (a > 0) & (a < A.N_SELF)
        a = np.where(ok, a, 0)
        self.radar_on = (self.radar_on | (a == A.RADAR_ON)) & (a != A.RADAR_OFF)
        self.jammer_on = (self.jammer_on | (a == A.JAMMER_ON)) & (a != A.JAMMER_OFF)
        self.route_on = (self.route_on | (a == A.ROUTE_ON)) & (a != A.ROUTE_OFF)
        chaff = a == A.CHAFF
        self.chaff_left -= chaff
        self.chaff_until = np.where(chaff, self.now[:, None] + self.cfg.chaff_duration_s, self.chaff_until)

    def _apply_fire(self, f: np.ndarray, mask: np.ndarray) -> None:
        flat = mask.reshape(self.B, self.E, -1)
        idx = np.clip(f - 1, 0, flat.shape[-1] - 1)
        ok = (f > 0) & (f - 1 < flat.shape[-1]) & np.take_along_axis(flat, idx[..., None], -1)[..., 0]
        kind, slot = idx % 3, idx // 3
        target = self.enemies[np.arange(self.E)[None, :], slot]
        desig = ok & (kind == A.DESIGNATE)
        self.designated = np.where(desig, target, self.designated)
        bs, es = np.nonzero(ok & (kind != A.DESIGNATE))
        if len(bs) == 0:
            return
        ws, tg = kind[bs, es], target[bs, es]
        wi = self.w_idx[es, ws]
        used = self.rounds_max[es, ws] - self.rounds[bs, es, ws]
        self.rounds[bs, es, ws] -= 1
        self.next_fire[bs, es, ws] = self.now[bs] + self.w_interval[wi]
        r = self.dist[bs, es, tg]
        gun = self.w_gun[wi]
        if gun.any():
            g = np.nonzero(gun)[0]
            p = pk_at(self.w_pk[wi[g]], r[g] / self.w_range[wi[g]])
            u = self.rng.random((len(g), 2))
            inc = damage_increment(self.w_dmg[wi[g]], u[:, 1])
            for i, k in enumerate(g):
                hit = bool(u[i, 0] < p[i])
                self._events.append({"type": "burst", "b": int(bs[k]), "shooter": int(es[k]), "target": int(tg[k]),
                                     "weapon": self.weapons[wi[k]].name, "hit": hit})
                if hit:
                    self._damage(int(bs[k]), int(es[k]), int(tg[k]), int(inc[i]))
        m = np.nonzero(~gun)[0]
        if len(m):
            b, e, t = bs[m], es[m], tg[m]
            slots = self.slot_base[e, ws[m]] + used[m]
            self.m_active[b, slots] = True
            self.m_pos[b, slots] = self.pos[b, e]
            d = self.pos[b, t] - self.pos[b, e]
            self.m_dir[b, slots] = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
            self.m_t[b, slots] = 0.0
            self.m_unlocked[b, slots] = 0.0
            self.m_target[b, slots] = t
            self.m_frac[b, slots] = r[m] / self.w_range[wi[m]]
            for k in m:
                self._events.append({"type": "launch", "b": int(bs[k]), "shooter": int(es[k]), "target": int(tg[k]),
                                     "weapon": self.weapons[wi[k]].name, "range_m": float(r[k])})

    def _apply_messages(self, msg: np.ndarray, mask: np.ndarray) -> None:
        idx = np.clip(msg - 1, 0, mask.shape[-1] - 1)
        ok = (msg > 0) & (msg - 1 < mask.shape[-1]) & np.take_along_axis(mask, idx[..., None], -1)[..., 0]
        for e in range(self.E):
            bs = np.nonzero(ok[:, e])[0]
            if len(bs) == 0:
                continue
            rs = self.friends[e, idx[bs, e]]
            newer = self.trk_t[bs, e] > self.trk_t[bs, rs]
            newer[np.arange(len(bs)), rs] = False
            self.trk_t[bs, rs] = np.where(newer, self.trk_t[bs, e], self.trk_t[bs, rs])
            self.trk_heading[bs, rs] = np.where(newer, self.trk_heading[bs, e], self.trk_heading[bs, rs])
            self.trk_pos[bs, rs] = np.where(newer[..., None], self.trk_pos[bs, e], self.trk_pos[bs, rs])
            self.trk_vel[bs, rs] = np.where(newer[..., None], self.trk_vel[bs, e], self.trk_vel[bs, rs])
            self.via_link[bs, rs] |= newer
            self.radar_fresh[bs, rs] &= ~newer
            self.ir_fresh[bs, rs] &= ~newer
            self.assigned[bs, rs] = self.designated[bs, e]
            self.assigned_t[bs, rs] = self.now[bs]

    def _move(self, manoeuvre: np.ndarray) -> None:
        dt, a = self.cfg.dt_s, np.clip(manoeuvre, -1.0, 1.0)
        on_route = self.route_on & ~self.ground
        if on_route.any():
            a = np.where(on_route[..., None], self._route_command(), a)
        air = self.alive & ~self.ground
        speed = np.clip(self.speed + a[..., 0] * self.accel * dt, self.vmin, self.vmax)
        omega = np.minimum(self.turn, self.cfg.gravity_m_s2 * self.gmax / np.maximum(speed, 1.0))
        heading = wrap(self.heading + a[..., 1] * omega * dt)
        alt = np.clip(self.pos[..., 2] + a[..., 2] * self.climb_max * dt, self.hmin, self.hmax)
        climb = (alt - self.pos[..., 2]) / dt
        vh = np.sqrt(np.maximum(speed ** 2 - climb ** 2, 0.0))
        vel = np.stack([vh * np.cos(heading), vh * np.sin(heading), climb], -1)
        self.speed = np.where(air, speed, self.speed)
        self.heading = np.where(air, heading, self.heading)
        self.vel = np.where(air[..., None], vel, 0.0)
        self.pos = self.pos + self.vel * dt
        turret = self.alive & self.ground & (self.slew > 0)
        self.turret = np.where(turret, wrap(self.turret + a[..., 1] * self.slew * dt), self.turret)

    def _route_command(self) -> np.ndarray:
        goal = self.route[np.arange(self.E)[None, :], self.route_idx]
        reached = np.linalg.norm((goal - self.pos)[..., :2], axis=-1) < self.cfg.waypoint_radius_m
        self.route_idx = np.where(reached, np.minimum(self.route_idx + 1, np.maximum(self.route_len - 1, 0)),
                                  self.route_idx)
        goal = self.route[np.arange(self.E)[None, :], self.route_idx]
        return steer(self.pos, self.heading, self.speed, goal, self.cruise, self.turn, self.climb_max, self.accel,
                     self.cfg.dt_s)

    def _fly_missiles(self, old_pos: np.ndarray) -> None:
        self.m_active &= np.take_along_axis(self.alive, self.m_target, 1)
        if not self.m_active.any():
            return
        n, dt = self.cfg.missile_substeps, self.cfg.dt_s
        semi = self.m_active & self.w_semi[self.slot_w][None, :]
        if semi.any():   # semi-active homing: the launcher must keep its radar on the target
            owner = self.slot_owner
            locked = self.alive[:, owner] & self.radar_on[:, owner] \
                & np.take_along_axis(self.radar_fresh[:, owner], self.m_target[..., None], 2)[..., 0]
            self.m_unlocked = np.where(semi & ~locked, self.m_unlocked + dt, 0.0)
            lost = semi & (self.m_unlocked > self.cfg.sarh_grace_s)
            for b, m in zip(*np.nonzero(lost)):
                self._events.append({"type": "intercept", "b": int(b), "shooter": int(owner[m]),
                                     "target": int(self.m_target[b, m]), "weapon": self.weapons[self.slot_w[m]].name,
                                     "outcome": "lost_lock", "chaff": False, "jammer": False})
            self.m_active &= ~lost
        h = dt / n
        bs, ms = np.nonzero(self.m_active)                 # only missiles in flight, as flat lists
        tg, wi = self.m_target[bs, ms], self.slot_w[ms]
        q0, q1 = old_pos[bs, tg], self.pos[bs, tg]
        w = (q1 - q0) / dt
        speed, turn, fuse, tmax = self.w_speed[wi][:, None], self.w_turn[wi] * h, self.w_fuse[wi], self.w_tmax[wi]
        p, u, tm = self.m_pos[bs, ms], self.m_dir[bs, ms], self.m_t[bs, ms]
        act = np.ones(len(bs), dtype=bool)
        for s in range(n):
            qa, qb = q0 + (q1 - q0) * (s / n), q0 + (q1 - q0) * ((s + 1) / n)
            r = qb - p
            dist = np.maximum(np.linalg.norm(r, axis=-1, keepdims=True), 1e-9)
            closing = speed - (w * r).sum(-1, keepdims=True) / dist
            aim = r + w * dist / np.maximum(closing, 0.2 * speed)         # lead: where the target will be
            d = aim / np.maximum(np.linalg.norm(aim, axis=-1, keepdims=True), 1e-9)
            u_new = rotate_towards(u, d, turn)
            p_new = p + u_new * speed * h
            d0, d1 = p - qa, p_new - qb                                   # closest approach within the sub-step
            dd = d1 - d0
            tau = np.clip(-(d0 * dd).sum(-1) / np.maximum((dd * dd).sum(-1), 1e-9), 0.0, 1.0)
            miss = np.linalg.norm(d0 + tau[:, None] * dd, axis=-1)
            p, u = np.where(act[:, None], p_new, p), np.where(act[:, None], u_new, u)
            tm = np.where(act, tm + h, tm)
            intercept = act & (miss <= fuse)
            if intercept.any():
                i = np.nonzero(intercept)[0]
                self._resolve(bs[i], ms[i], self.now[bs[i]] + (s + tau[i]) * h)
                act &= ~intercept
                act &= self.alive[bs, tg]
            act &= tm < tmax
        self.m_pos[bs, ms], self.m_dir[bs, ms], self.m_t[bs, ms], self.m_active[bs, ms] = p, u, tm, act

    def _resolve(self, bs: np.ndarray, ms: np.ndarray, when: np.ndarray) -> None:
        """Fused missiles: countermeasures, then P(hit) from the launch-range table, then damage."""
        tg, wi, shooter = self.m_target[bs, ms], self.slot_w[ms], self.slot_owner[ms]
        u = self.rng.random((len(bs), 4))
        radar = self.w_radar[wi]
        chaff = radar & (when < self.chaff_until[bs, tg])
        jam = radar & self.jammer_on[bs, tg]
        decoyed = chaff & (u[:, 0] < self.cfg.p_chaff)
        jammed = jam & ~decoyed & (u[:, 1] < self.cfg.p_jam)
        hit = ~decoyed & ~jammed & (u[:, 2] < pk_at(self.w_pk[wi], self.m_frac[bs, ms]))
        inc = damage_increment(self.w_dmg[wi], u[:, 3])
        for k in range(len(bs)):
            outcome = "chaff" if decoyed[k] else "jammer" if jammed[k] else "hit" if hit[k] else "miss"
            self._events.append({"type": "intercept", "b": int(bs[k]), "shooter": int(shooter[k]),
                                 "target": int(tg[k]), "weapon": self.weapons[wi[k]].name, "outcome": outcome,
                                 "chaff": bool(chaff[k]), "jammer": bool(jam[k])})
            if hit[k]:
                self._damage(int(bs[k]), int(shooter[k]), int(tg[k]), int(inc[k]))

    def _damage(self, b: int, shooter: int, target: int, levels: int) -> None:
        before = int(self.damage[b, target])
        after = min(3, before + levels)
        self.damage[b, target] = after
        self._inflicted[b, shooter, target] += after - before
        if after >= 3 and self.alive[b, target]:
            self.alive[b, target] = False
            self.radar_on[b, target] = self.jammer_on[b, target] = self.route_on[b, target] = False

    # --- sensing ------------------------------------------------------------------------------------

    def _sense(self, which: np.ndarray | None = None) -> None:
        """Update every entity's tracks and warnings from the present state (only ``which`` scenarios if given)."""
        cfg, now = self.cfg, self.now
        rel = self.pos[:, None, :, :] - self.pos[:, :, None, :]          # [b, observer, target]
        self.dist = r = np.linalg.norm(rel, axis=-1)
        self.bearing = np.arctan2(rel[..., 1], rel[..., 0])
        off = np.abs(wrap(self.bearing - self.heading[:, :, None]))
        enemy = self.side[:, None] != self.side[None, :]
        pair = enemy & self.alive[:, :, None] & self.alive[:, None, :]
        u = self.rng.random((self.B, self.E, self.E, 2))
        # Radar: range scaled by the target's RCS and cut by its jammer (burn-through); Pd ~ 1 - (R/Rmax)^4.
        reach = self.radar_range[None, :, None] * self.rcs[None, None, :] \
            * np.where(self.jammer_on[:, None, :], cfg.jam_range_factor, 1.0)
        frac = np.where(reach > 0, r / np.maximum(reach, 1e-9), np.inf)
        pd = self.radar_pd[None, :, None] * np.clip(1 - frac ** cfg.radar_pd_exponent, 0.0, 1.0)
        focused = self.designated[:, :, None] == np.arange(self.E)[None, None, :]   # single-target track
        pd = np.where(focused & (frac < 1), 1.0, pd)
        radar = pair & self.radar_on[:, :, None] & (off <= self.radar_half[None, :, None]) & (frac < 1) \
            & (u[..., 0] < pd)
        # IR: passive, short range, aspect-dependent for aircraft (tail-on sees the exhaust).
        speed = np.linalg.norm(self.vel, axis=-1, keepdims=True)
        vhat = np.where(speed > 1e-6, self.vel / np.maximum(speed, 1e-9), 0.0)
        to_observer = -rel / np.maximum(r[..., None], 1e-9)
        tail = (1 - (vhat[:, None, :, :] * to_observer).sum(-1)) / 2
        aspect = np.where(self.ground[None, None, :], 1.0, cfg.ir_front_factor + (1 - cfg.ir_front_factor) * tail)
        ir_reach = self.ir_range[None, :, None] * self.ir_sig[None, None, :] * aspect
        ir = pair & self.has_ir[None, :, None] & (off <= self.ir_half[None, :, None]) & (r < ir_reach) \
            & (u[..., 1] < cfg.ir_pd)
        # Own sensors, then friends' position reports over the datalink (PPLI) every step.
        friend = ~enemy & ~np.eye(self.E, dtype=bool) & self.alive[:, :, None] & self.alive[:, None, :]
        update = radar | ir | friend
        trk_t = np.where(update, now[:, None, None], self.trk_t)
        trk_pos = np.where(update[..., None], self.pos[:, None, :, :], self.trk_pos)
        trk_vel = np.where(update[..., None], self.vel[:, None, :, :], self.trk_vel)
        trk_heading = np.where(update, self.heading[:, None, :], self.trk_heading)
        via_link = (self.via_link & ~(radar | ir)) | friend
        # Stale tracks drop; a destroyed entity's track is dropped by everyone (kill reports are public).
        stale = (now[:, None, None] - trk_t > cfg.track_timeout_s) | ~self.alive[:, None, :]
        trk_t = np.where(stale, UNKNOWN_T, trk_t)
        via_link &= ~stale
        designated = np.where(np.take_along_axis(self.alive, np.maximum(self.designated, 0), 1), self.designated, -1)
        # Warnings: a radar lock, and radar-guided missiles in flight at oneself (RWR). IR missiles are
        # passive and give none, so neither side's rules can react to them (paper: no IR defence).
        rwr_lock = (radar & enemy[None]).any(1)
        warn_count = np.zeros((self.B, self.E), dtype=np.int64)
        warn_range, warn_bearing = np.full((self.B, self.E), np.inf), np.zeros((self.B, self.E))
        if self.M:
            guided = self.m_active & self.w_radar[self.slot_w][None, :]
            onehot = guided[..., None] & (self.m_target[..., None] == np.arange(self.E))
            m_rel = self.m_pos - np.take_along_axis(self.pos, self.m_target[..., None].repeat(3, -1), 1)
            ranges = np.where(onehot, np.linalg.norm(m_rel, axis=-1)[..., None], np.inf)
            warn_count, warn_range = onehot.sum(1), ranges.min(1)
            m_bear = np.arctan2(m_rel[..., 1], m_rel[..., 0])
            warn_bearing = np.where(warn_count > 0, np.take_along_axis(m_bear, ranges.argmin(1), 1), 0.0)
        new = {"trk_t": trk_t, "trk_pos": trk_pos, "trk_vel": trk_vel, "trk_heading": trk_heading,
               "via_link": via_link, "radar_fresh": radar, "ir_fresh": ir, "designated": designated,
               "rwr_lock": rwr_lock, "warn_count": warn_count, "warn_range": warn_range, "warn_bearing": warn_bearing}
        for name, value in new.items():
            if which is not None:
                keep = np.asarray(which).reshape(-1, *([1] * (value.ndim - 1)))
                value = np.where(keep, value, getattr(self, name))
            setattr(self, name, value)
        self._masks = self.masks()

    # --- masks --------------------------------------------------------------------------------------

    def masks(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Valid actions of every entity now: self (B, E, 8), fire (B, E, nE, 3), message (B, E, nF)."""
        alive, ground = self.alive, self.ground
        s = np.zeros((self.B, self.E, A.N_SELF), dtype=bool)
        s[..., A.SELF_NONE] = True
        s[..., A.RADAR_ON] = alive & self.has_radar & ~self.radar_on & ~self.jammer_on
        s[..., A.RADAR_OFF] = alive & self.radar_on
        s[..., A.JAMMER_ON] = alive & self.has_jammer & ~self.jammer_on & ~self.radar_on
        s[..., A.JAMMER_OFF] = alive & self.jammer_on
        s[..., A.CHAFF] = alive & (self.chaff_left > 0)
        s[..., A.ROUTE_ON] = alive & ~ground & (self.route_len > 0) & ~self.route_on
        s[..., A.ROUTE_OFF] = alive & self.route_on

        rows = np.arange(self.E)[:, None]
        tg = self.enemies
        slot_ok = tg >= 0
        tgc = np.where(slot_ok, tg, 0)
        target_alive = self.alive[:, tgc] & slot_ok
        r = self.dist[:, rows, tgc]
        known = (self.now[:, None, None] - self.trk_t[:, rows, tgc]) <= self.cfg.track_timeout_s
        f = np.zeros((self.B, self.E, tg.shape[1], 3), dtype=bool)
        # The radar weapon needs the radar on and its track of the target; the IR weapon its seeker's track.
        for k, fresh in ((0, self.radar_fresh & self.radar_on[:, :, None]), (1, self.ir_fresh)):
            wi = self.w_idx[:, k]
            wc = np.maximum(wi, 0)
            kind_ok = np.where(self.ground[tgc], self.w_surface[wc][:, None], self.w_air[wc][:, None]) \
                & (wi >= 0)[:, None]
            ok = alive[:, :, None] & target_alive & kind_ok[None] & fresh[:, rows, tgc] \
                & (r <= self.w_range[wc][None, :, None]) & (r >= self.w_min[wc][None, :, None]) \
                & (self.rounds[:, :, k] > 0)[..., None] & (self.now[:, None] >= self.next_fire[:, :, k])[..., None]
            gun = self.w_gun[wc] & (wi >= 0)
            if gun.any():
                b = self.bearing[:, rows, tgc]
                laid = np.abs(wrap(b - self.turret[..., None])) <= self.w_aim[wc][None, :, None]
                sector = np.abs(wrap(b - self.heading[..., None])) <= self.sector_half[None, :, None]
                ok &= np.where(gun[None, :, None], laid & sector, True)
            f[..., k] = ok
        f[..., A.DESIGNATE] = alive[:, :, None] & target_alive & known

        fr = self.friends
        fc = np.where(fr >= 0, fr, 0)
        m = alive[:, :, None] & self.alive[:, fc] & (fr >= 0)
        return s, f, m

    # --- what an entity knows -----------------------------------------------------------------------

    def own_missiles(self) -> np.ndarray:
        """(B, E, E): missiles of each entity in flight at each target."""
        B, E = self.B, self.E
        if not self.M:
            return np.zeros((B, E, E), dtype=np.int64)
        b = np.repeat(np.arange(B)[:, None], self.M, 1)
        flat = (b * E + self.slot_owner[None, :]) * E + self.m_target
        return np.bincount(flat[self.m_active], minlength=B * E * E).reshape(B, E, E)
