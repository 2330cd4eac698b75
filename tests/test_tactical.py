"""The tactical simulator (paper ``001_…`` §3–§5): kinematics, missiles, sensors, masks, rewards, done, envs, rules."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mghdata import tactical
from mghdata.errors import BadArgumentError, BadInputError
from mghdata.tactical import actions as A
from mghdata.tactical.behaviours import load_behaviour
from mghdata.tactical.scenario import builtin_scenarios, compass_to_yaw, load_scenario, scenario_from_dict
from mghdata.tactical.sim import TacticalSim, damage_increment, pk_at, wrap
from mghdata.tactical.vec_env import TacticalVecEnv, done_flags, first_episodes, hit_rewards

IDLE = "mghdata.tactical.behaviours:StraightAndLevel"
SCENARIOS = ["a2a-3v3", "a2g-3v3", "a2g-3v2"]


def duel(target_y: float = 5000.0, target_heading: float = 0.0, target: str = "MiG-29", target_alt: float = 8000.0,
         shooter: dict | None = None, target_overrides: dict | None = None, weapons: dict | None = None,
         num_envs: int = 1) -> TacticalSim:
    """An F-16 at the origin heading north (radar on, Pd 1) and one target ahead of it, flying straight."""
    data = {"name": "duel", "weapons": weapons or {}, "entities": [
        {"name": "F-16", "side": "blue", "platform": "F-16", "intelligent": True, "behaviour": IDLE,
         "overrides": {"radar": {"pd": 1.0}, **(shooter or {})},
         "start": {"x": 0, "y": 0, "alt": 8000, "heading_deg": 0, "speed": 300, "radar": True}},
        {"name": "T", "side": "red", "platform": target, "behaviour": IDLE, "overrides": target_overrides or {},
         "start": {"x": 0, "y": target_y, "alt": target_alt, "heading_deg": target_heading, "speed": 250}}]}
    return TacticalSim(scenario_from_dict(data), num_envs)


def orders(sim: TacticalSim, manoeuvre: np.ndarray | None = None, **groups: dict[int, int]) -> tuple:
    """Idle orders for every entity, with ``self_action={entity: id}``, ``fire=...``, ``message=...`` set."""
    ids = {name: np.zeros((sim.B, sim.E), dtype=np.int64) for name in ("self_action", "fire", "message")}
    for name, per_entity in groups.items():
        for e, value in per_entity.items():
            ids[name][:, e] = value
    man = np.zeros((sim.B, sim.E, 3)) if manoeuvre is None else manoeuvre
    return man, ids["self_action"], ids["fire"], ids["message"]


# --- scenarios and behaviours as data --------------------------------------------------------------

def test_builtin_scenarios_match_the_paper():
    assert set(SCENARIOS) <= set(builtin_scenarios())
    a2a, a2g, a2g32 = (load_scenario(s) for s in SCENARIOS)
    assert a2a.intelligent == ["F-16_01", "F-16_02"] == a2g.intelligent
    assert a2g32.intelligent == ["F-16_01"] and "F-16_02" not in a2g32.names
    assert [e.platform.name for e in a2a.entities if e.side == "red"] == ["MiG-29"] * 3
    assert "ZSU-23-4" in [e.platform.name for e in a2g.entities if e.side == "red"]
    assert all(s.max_steps == 250 for s in (a2a, a2g, a2g32))
    assert compass_to_yaw(0.0) == pytest.approx(math.pi / 2) and compass_to_yaw(90.0) == pytest.approx(0.0)


def test_bad_scenarios_name_every_problem(tmp_path):
    bad = {"entities": [{"name": "a", "side": "green", "platform": "F-16", "behaviour": IDLE},
                        {"name": "b", "side": "red", "platform": "Zeppelin", "behaviour": IDLE}]}
    with pytest.raises(BadInputError) as err:
        scenario_from_dict(bad)
    message = str(err.value)
    assert "a.side: expected one of" in message and "Zeppelin" in message and "intelligent" in message
    typo = {"entities": [{"name": "a", "side": "blue", "platform": "F-16", "behaviour": IDLE, "intelligent": True,
                          "start": {"heading": 90}}], "max_step": 10}
    with pytest.raises(BadInputError) as err:
        scenario_from_dict(typo)
    assert "max_step" in str(err.value) and "heading" in str(err.value)
    with pytest.raises(BadArgumentError, match="unknown scenario"):
        load_scenario("no-such-scenario")
    path = tmp_path / "broken.yaml"
    path.write_text("entities: [")
    with pytest.raises(BadInputError, match="not valid YAML"):
        load_scenario(path)


def test_behaviours_load_by_module_path_never_eval(tmp_path, monkeypatch):
    (tmp_path / "my_rules.py").write_text(textwrap.dedent("""
        from mghdata.tactical import actions
        from mghdata.tactical.behaviours import Behaviour, Command
        class Circle(Behaviour):
            def act(self, view):
                cmd = Command.idle(view.B, view.n)
                cmd.self_action[:] = actions.ROUTE_OFF     # the route autopilot would fly it otherwise
                cmd.manoeuvre[..., 1] = self.params.get("rate", 1.0)
                return cmd
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert load_behaviour("my_rules:Circle", rate=0.5).params == {"rate": 0.5}
    env = TacticalVecEnv("a2a-3v3", 2, behaviours={"MiG-29_1": "my_rules:Circle"})
    env.reset(seed=0)
    h0 = env.sim.heading[:, 3].copy()
    env.step(np.zeros((2, 2, 3)), np.zeros((2, 2), dtype=np.int64))
    assert np.all(np.abs(wrap(env.sim.heading[:, 3] - h0)) > 0.1)   # the loaded rule flies MiG-29_1
    for spec in ("os:system", "no_such_module:X", "my_rules", "__import__('os'):x"):
        with pytest.raises(BadArgumentError):
            load_behaviour(spec)


# --- kinematics, sensors, missiles -----------------------------------------------------------------

def test_aircraft_kinematics_respect_rate_limits():
    sim = TacticalSim(load_scenario("a2a-3v3"), 16)
    sim.reset(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    air = ~sim.ground
    for _ in range(60):
        speed, heading, alt = sim.speed.copy(), sim.heading.copy(), sim.pos[..., 2].copy()
        man = rng.choice([-1.0, 1.0, 3.0, -7.0], size=(16, sim.E, 3))   # out-of-range orders are clipped
        sim.step(*orders(sim, man))
        dt = sim.cfg.dt_s
        assert np.all(np.abs(sim.speed - speed)[:, air] <= sim.accel[air] * dt + 1e-9)
        assert np.all(np.abs(wrap(sim.heading - heading))[:, air] <= sim.turn[air] * dt + 1e-9)
        assert np.all(np.abs(sim.pos[..., 2] - alt)[:, air] <= sim.climb_max[air] * dt + 1e-9)
        assert np.all((sim.speed[:, air] >= sim.vmin[air] - 1e-9) & (sim.speed[:, air] <= sim.vmax[air] + 1e-9))
        assert np.all((sim.pos[:, air, 2] >= sim.hmin[air]) & (sim.pos[:, air, 2] <= sim.hmax[air]))
    # A full-rate turn is the platform's turn rate, capped by max_g at speed: min(15 deg/s, 9 g / v).
    sim.reset()
    h0, v = sim.heading[0, 1], sim.speed[0, 1]
    man = np.zeros((16, sim.E, 3))
    man[:, 1, 1] = 1.0
    sim.route_on[:] = False
    sim.step(*orders(sim, man))
    expected = min(math.radians(15), 9 * 9.81 / v)
    assert wrap(sim.heading[0, 1] - h0) == pytest.approx(expected)


def test_missile_flies_at_its_speed_within_its_turn_limit_and_intercepts_on_time():
    sim = duel(target_y=10_000.0)                     # target flees north at 250 m/s, 10 km ahead
    sim.reset(np.random.default_rng(0))
    f = A.fire_id(A.FIRE_RADAR, 0)
    assert sim.masks()[1][0, 0, 0, A.FIRE_RADAR]
    result = sim.step(*orders(sim, fire={0: f}))
    assert [e["type"] for e in result.events] == ["launch"]
    weapon = sim.weapons[sim.w_idx[0, 0]]
    max_turn = sim.cfg.gravity_m_s2 * weapon.max_g / weapon.speed_m_s
    t_hit, last = None, (sim.m_pos[0, 0].copy(), sim.m_dir[0, 0].copy())
    for step in range(2, 40):
        result = sim.step(*orders(sim))
        if sim.m_active[0, 0]:
            moved = np.linalg.norm(sim.m_pos[0, 0] - last[0])
            assert moved == pytest.approx(weapon.speed_m_s * sim.cfg.dt_s, rel=1e-6)
            turn = math.acos(min(1.0, float(sim.m_dir[0, 0] @ last[1])))
            assert turn <= max_turn * sim.cfg.dt_s + 1e-9
            last = (sim.m_pos[0, 0].copy(), sim.m_dir[0, 0].copy())
        if any(e["type"] == "intercept" for e in result.events):
            t_hit = step
            break
    # Launched at 10 km (the target moved 250 m during the launch step) and closing at 1200 - 250 m/s.
    assert t_hit is not None and abs(t_hit - (1 + 10_250 / (1200 - 250))) <= 1.0


def test_missile_runs_out_of_flight_time_against_a_target_beyond_its_reach():
    short = load_scenario("a2a-3v3").entities[1].platform.radar_weapon.weapon   # AIM-120 with a 30 s motor
    raw = {k: getattr(short, k) for k in ("guidance", "targets", "max_range_m", "speed_m_s", "max_g", "pk", "damage")}
    raw["max_flight_s"] = 30.0
    # A 39 km tail chase: 30 s x (1200 - 250) m/s = 28.5 km < 39 km.
    sim = duel(target_y=39_000.0, weapons={"SHORT-120": raw}, shooter={"radar_weapon": {"type": "SHORT-120"}})
    sim.reset(np.random.default_rng(0))
    sim.step(*orders(sim, fire={0: A.fire_id(A.FIRE_RADAR, 0)}))
    assert sim.m_active[0].sum() == 1
    outcomes = []
    for _ in range(50):
        outcomes += [e for e in sim.step(*orders(sim)).events if e["type"] == "intercept"]
    assert not sim.m_active[0].any() and outcomes == [] and sim.damage[0, 1] == 0


def test_hit_probability_and_damage_tables():
    table = np.array([[0.9, 0.85, 0.75, 0.6, 0.4]] * 7)
    frac = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.125, 2.0])
    np.testing.assert_allclose(pk_at(table, frac), [0.9, 0.85, 0.75, 0.6, 0.4, 0.875, 0.4])
    u = np.random.default_rng(0).random(100_000)
    inc = damage_increment(np.repeat([[0.1, 0.2, 0.7]], len(u), 0), u)
    np.testing.assert_allclose(np.bincount(inc, minlength=4)[1:] / len(u), [0.1, 0.2, 0.7], atol=0.01)


def test_ir_detection_is_aspect_dependent():
    # 12 km: inside the F-16's IR range tail-on (18 km), outside head-on (18 x 0.4 = 7.2 km) for 5 steps
    # of a 550 m/s head-on closure.
    seen = []
    for heading in (0, 180):
        sim = duel(target_y=12_000, target_heading=heading)
        sim.reset(np.random.default_rng(0))
        count = 0
        for _ in range(5):
            sim.step(*orders(sim))
            count += int(sim.ir_fresh[0, 0, 1])
        seen.append(count)
    assert seen[0] >= 4 and seen[1] == 0               # IR Pd is 0.95 a step tail-on, nothing head-on


def test_radar_off_masks_radar_missiles_and_radar_jammer_exclude_each_other():
    sim = duel(target_y=5000.0)                       # tail-on at 5 km: radar and IR both have it
    sim.reset(np.random.default_rng(0))
    s, f, _ = sim.masks()
    assert f[0, 0, 0, A.FIRE_RADAR] and f[0, 0, 0, A.FIRE_IR] and f[0, 0, 0, A.DESIGNATE]
    assert s[0, 0, A.RADAR_OFF] and not s[0, 0, A.RADAR_ON] and not s[0, 0, A.JAMMER_ON]
    sim.step(*orders(sim, self_action={0: A.RADAR_OFF}))
    s, f, _ = sim.masks()
    assert not f[0, 0, 0, A.FIRE_RADAR] and f[0, 0, 0, A.FIRE_IR]
    assert s[0, 0, A.JAMMER_ON] and s[0, 0, A.RADAR_ON]
    # A masked action reaching the simulator is ignored: no launch, no round spent.
    rounds = sim.rounds.copy()
    result = sim.step(*orders(sim, fire={0: A.fire_id(A.FIRE_RADAR, 0)}))
    assert result.events == [] and np.array_equal(sim.rounds, rounds)
    sim.chaff_left[:] = 0
    assert not sim.masks()[0][0, 0, A.CHAFF]


def test_chaff_and_jammer_lower_radar_missile_hits_and_do_nothing_against_ir():
    """Many vectorised engagements with a fixed seed: hit rates against the configured probabilities."""
    B = 3000

    def hit_rate(kind: int, chaff: bool, jammer: bool) -> float:
        sim = duel(target_y=5000.0, num_envs=B)
        sim.reset(np.random.default_rng(kind * 4 + 2 * chaff + jammer))
        sim.jammer_on[:, 1] = jammer
        sim.chaff_until[:, 1] = np.inf if chaff else -1.0
        hits = intercepts = 0
        sim.step(*orders(sim, fire={0: A.fire_id(kind, 0)}))
        for _ in range(15):
            events = [e for e in sim.step(*orders(sim)).events if e["type"] == "intercept"]
            intercepts += len(events)
            hits += sum(e["outcome"] == "hit" for e in events)
        assert intercepts >= 0.95 * B                 # a 5 km tail chase always reaches the target
        return hits / intercepts

    cfg = duel().cfg
    radar_pk = pk_at(np.array([[0.90, 0.85, 0.75, 0.60, 0.40]]), np.array([5000 / 40000]))[0]
    clean, chaff, jam = hit_rate(A.FIRE_RADAR, False, False), hit_rate(A.FIRE_RADAR, True, False), \
        hit_rate(A.FIRE_RADAR, False, True)
    both = hit_rate(A.FIRE_RADAR, True, True)
    assert clean == pytest.approx(radar_pk, abs=0.03)
    assert chaff == pytest.approx(radar_pk * (1 - cfg.p_chaff), abs=0.03)
    assert jam == pytest.approx(radar_pk * (1 - cfg.p_jam), abs=0.03)
    assert both == pytest.approx(radar_pk * (1 - cfg.p_chaff) * (1 - cfg.p_jam), abs=0.03)
    ir_clean, ir_both = hit_rate(A.FIRE_IR, False, False), hit_rate(A.FIRE_IR, True, True)
    assert ir_clean == pytest.approx(ir_both, abs=0.03) and ir_clean > 0.8


def test_semi_active_missile_is_lost_when_the_launcher_drops_its_lock():
    sim = duel(target_y=20_000.0, shooter={"radar_weapon": {"type": "R-27R", "rounds": 2}})
    sim.reset(np.random.default_rng(0))
    sim.step(*orders(sim, fire={0: A.fire_id(A.FIRE_RADAR, 0)}))
    sim.step(*orders(sim, self_action={0: A.RADAR_OFF}))
    outcomes = [e["outcome"] for _ in range(6) for e in sim.step(*orders(sim)).events if e["type"] == "intercept"]
    assert outcomes == ["lost_lock"] and not sim.m_active.any()


def test_zsu_cannot_engage_from_behind_and_slews_its_turret_at_a_limited_rate():
    def zsu_and_f16(y: float) -> TacticalSim:
        data = {"name": "zsu", "entities": [
            {"name": "F-16", "side": "blue", "platform": "F-16", "intelligent": True, "behaviour": IDLE,
             "start": {"x": 0, "y": y, "alt": 500, "heading_deg": 90, "speed": 250}},
            {"name": "ZSU", "side": "red", "platform": "ZSU-23-4", "behaviour": IDLE,
             "overrides": {"radar": {"pd": 1.0}},
             "start": {"x": 0, "y": 0, "alt": 0, "heading_deg": 180, "radar": True}}]}
        sim = TacticalSim(scenario_from_dict(data), 1)
        sim.reset(np.random.default_rng(0))
        return sim

    # The ZSU faces south: an aircraft 2 km in front is seen and, the turret laid, can be shot at;
    # one 2 km behind is outside its sight sector.
    front, behind = zsu_and_f16(-2000.0), zsu_and_f16(2000.0)
    assert front.radar_fresh[0, 1, 0] and front.masks()[1][0, 1, 0, A.FIRE_RADAR]
    assert not behind.radar_fresh[0, 1, 0] and not behind.masks()[1][0, 1, 0, A.FIRE_RADAR]
    front.turret[:] = front.heading + 1.0              # turret 1 rad off the target: the gun may not fire
    assert not front.masks()[1][0, 1, 0, A.FIRE_RADAR]
    man = np.zeros((1, 2, 3))
    man[0, 1, 1] = 1.0
    t0 = front.turret[0, 1]
    front.step(*orders(front, man))
    assert wrap(front.turret[0, 1] - t0) == pytest.approx(math.radians(20) * front.cfg.dt_s)


def test_commander_assigns_targets_over_the_datalink_before_the_wingmen_see_them():
    env = TacticalVecEnv("a2a-3v3", 1)
    env.reset(seed=0)
    sim = env.sim
    assert (sim.assigned[0, 1:3] == -1).all()
    for _ in range(4):
        env.step(*env.rule_actions())
    own_radar = sim.radar_fresh[0, 1:3, 3:].any()
    assert not own_radar                                   # still ~75 km out: beyond the F-16s' 60 km radar
    assert set(sim.assigned[0, 1:3].tolist()) <= {3, 4, 5} and sim.assigned[0, 1] != sim.assigned[0, 2]
    known = sim.via_link[0, 1, 3:] & (sim.now[0] - sim.trk_t[0, 1, 3:] <= sim.cfg.track_timeout_s)
    assert known.any()                                     # the F-22's tracks, received by message
    # A message to a destroyed friend is masked.
    sim.alive[0, 2] = False
    assert not sim.masks()[2][0, 1, sim.friend_slot[1, 2]]


def test_random_start_varies_with_the_seed_and_constant_start_does_not():
    def start(seed: int, random_start: bool) -> np.ndarray:
        env = TacticalVecEnv("a2g-3v3", 2, random_start=random_start)
        env.reset(seed=seed)
        return np.concatenate([env.sim.pos.ravel(), env.sim.heading.ravel()])

    np.testing.assert_array_equal(start(0, False), start(1, False))
    np.testing.assert_array_equal(start(0, True), start(0, True))
    assert not np.array_equal(start(0, True), start(1, True))
    env = TacticalVecEnv("a2g-3v3", 64, random_start=True)
    env.reset(seed=0)
    spread = env.scenario.randomise
    offset = env.sim.pos[..., :2] - np.array([[e.start.x, e.start.y] for e in env.scenario.entities])
    assert np.abs(offset).max() <= spread.position_m and np.abs(offset).max() > 0.5 * spread.position_m


# --- rewards, done, masks, envs --------------------------------------------------------------------

def test_reward_accounting_reproduces_the_papers_maxima():
    # One agent destroys three enemies on separate steps (the last ends the episode): 600.
    inflicted = np.array([[[3]], [[3]], [[3]]], dtype=float)
    terminal = np.array([[False], [False], [True]])
    total = sum(hit_rewards(np.zeros((1, 1)), inflicted[k], terminal[k])[1].sum() for k in range(3))
    assert total == pytest.approx(600.0)
    # Two agents: kills by agent 0, agent 1, then agent 0 at the end: 2 x 200 + 2 x 200 + 200 = 1000.
    steps = [(np.array([[3.0, 0.0]]), False), (np.array([[0.0, 3.0]]), False), (np.array([[3.0, 0.0]]), True)]
    total = sum(hit_rewards(np.zeros((1, 2)), inf, np.array([t]))[1].sum() for inf, t in steps)
    assert total == pytest.approx(1000.0)
    assert sum(hit_rewards(np.zeros((1, 2)), inf, np.array([t]), "shooter")[1].sum() for inf, t in steps) == 600.0
    # Linear in damage levels; the own-hit punishment is -500 for total destruction, whoever the agent.
    own, enemy = hit_rewards(np.array([[1.0, 3.0]]), np.array([[1.0, 0.0]]), np.array([False]))
    np.testing.assert_allclose(own, [[-500 / 3, -500.0]])
    np.testing.assert_allclose(enemy, [[200 / 3, 200 / 3]])


def test_batched_rewards_equal_per_item_rewards():
    rng = np.random.default_rng(0)
    own, inflicted, terminal = rng.integers(0, 4, (32, 2)), rng.integers(0, 4, (32, 2)), rng.random(32) < 0.3
    batch = hit_rewards(own, inflicted, terminal)
    for b in range(32):
        one = hit_rewards(own[b:b + 1], inflicted[b:b + 1], terminal[b:b + 1])
        np.testing.assert_allclose(batch[0][b], one[0][0])
        np.testing.assert_allclose(batch[1][b], one[1][0])


@pytest.mark.parametrize("scenario", ["a2g-3v3", "a2g-3v2"])
def test_episode_rewards_follow_the_papers_accounting(scenario):
    """Episode totals = 200/3 x (A x levels dealt before the last step + levels dealt on it); maxima 1000 / 600."""
    env = TacticalVecEnv(scenario, 48, autoreset=False)
    env.reset(seed=0)
    n = len(env.agents)
    expected, total, own = np.zeros(48), np.zeros(48), np.zeros(48)
    done = np.zeros(48, dtype=bool)
    while not done.all():
        _, _, _, terminated, truncated, info = env.step(*env.rule_actions())
        live = ~done
        levels = info["inflicted"].sum(-1)
        expected += np.where(live, np.where(terminated, levels, n * levels), 0) * 200 / 3
        total += np.where(live, info["enemy_hit"].sum(-1), 0)
        own += np.where(live, info["own_hit"].sum(-1), 0)
        one_hit_wins = live & terminated & (info["outcome"] == "win") & (levels == 3) if "outcome" in info else None
        if one_hit_wins is not None and one_hit_wins.any():   # the last enemy destroyed by a single hit
            np.testing.assert_allclose(total[one_hit_wins], 200.0 * (3 * n - (n - 1)), atol=1e-6)
        done |= terminated | truncated
    np.testing.assert_allclose(total, expected, atol=1e-6)
    assert total.max() <= (1200 - 200 / 3 if n == 2 else 600) + 1e-6 and own.min() >= -500.0 * n - 1e-6
    assert np.isclose(total, 1000.0 if n == 2 else 600.0).any()     # rule-based wins reach the paper's maximum


def test_done_conditions():
    alive = np.ones((4, 6), dtype=bool)
    intelligent = np.array([False, True, True, False, False, False])
    enemies = np.array([3, 4, 5])
    alive[1, 2] = False                               # an intelligent entity destroyed
    alive[2, 3:] = False                              # every enemy destroyed
    alive[3, 0] = False                               # only the (rule-based) commander lost: play on
    t = np.array([10, 10, 10, 250])
    terminated, truncated = done_flags(alive, intelligent, enemies, t, 250)
    assert terminated.tolist() == [False, True, True, False] and truncated.tolist() == [False, False, False, True]
    env = TacticalVecEnv("a2a-3v3", 3, max_steps=5, autoreset=False)
    env.reset(seed=0)
    env.sim.alive[0, 1] = False
    env.sim.alive[1, 3:] = False
    for step in range(5):
        *_, terminated, truncated, info = env.step(np.zeros((3, 2, 3)), np.zeros((3, 2), dtype=np.int64))
        if step == 0:
            assert terminated.tolist() == [True, True, False] and list(info["outcome"][:2]) == ["loss", "win"]
    assert truncated[2] and info["outcome"][2] == "timeout"


def test_masks_in_both_layouts_and_layout_round_trip():
    single, groups = TacticalVecEnv("a2a-3v3", 4), TacticalVecEnv("a2a-3v3", 4, layout="groups")
    layout = single.layout
    assert (layout.n_enemies, layout.n_friends, layout.n_single) == (3, 2, 8 + 9 + 2)
    _, m1, _ = single.reset(seed=0)
    _, m2, _ = groups.reset(seed=0)
    assert m1.shape == (4, 2, 19) and m2.shape == (4, 2, 8 + 10 + 3) and m1.dtype == np.int8
    assert np.all(m1[..., 0] == 1)
    s, f, m = layout.split_mask(m2)
    assert np.all(s[..., 0] == 1) and np.all(f[..., 0] == 1) and np.all(m[..., 0] == 1)
    np.testing.assert_array_equal(np.concatenate([s, f[..., 1:], m[..., 1:]], -1), m1)
    ids = np.arange(layout.n_single)
    np.testing.assert_array_equal(layout.groups_to_single(layout.single_to_groups(ids)), ids)
    assert len(layout.action_names()) == layout.n_single


def test_observations_are_decentralised_and_state_is_global():
    env = TacticalVecEnv("a2a-3v3", 1)
    obs, _, _ = env.reset(seed=0)
    sim = env.sim
    assert not sim.radar_fresh[0, 1:3, 3:].any()     # 80 km out: beyond the F-16s' radar
    state = env.state()
    sim.pos[0, 4] += np.array([20_000.0, -30_000.0, 1000.0])   # move an enemy nobody on their side tracks
    obs2, _ = env.observe()
    np.testing.assert_array_equal(obs, obs2)
    assert not np.array_equal(state, env.state())
    assert obs.shape == (1, 2, env.obs_size) and state.shape == (1, env.state_size)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_pettingzoo_parallel_api(scenario):
    parallel_api_test(tactical.parallel_env(scenario=scenario), num_cycles=300)


def test_pettingzoo_groups_layout_and_spaces():
    env = tactical.parallel_env(scenario="a2g-3v2", layout="groups")
    parallel_api_test(env, num_cycles=100)
    obs, _ = env.reset(seed=0)
    assert env.possible_agents == ["F-16_01"]
    assert env.observation_space("F-16_01").contains(obs["F-16_01"])
    action = env.action_space("F-16_01").sample(mask=obs["F-16_01"]["action_mask"])
    assert env.action_space("F-16_01").contains(action) and action["tactical"].shape == (3,)
    assert env.state().shape == env.state_space.shape
    assert set(env.rule_actions()) == {"F-16_01"}


def test_same_seed_same_episode_other_seed_other_episode():
    def rollout(seed: int, random_start: bool = True) -> list[np.ndarray]:
        env = tactical.parallel_env(scenario="a2a-3v3", random_start=random_start)
        obs, _ = env.reset(seed=seed)
        for agent in env.possible_agents:
            env.action_space(agent).seed(7)
        trace = []
        for _ in range(120):
            if not env.agents:
                break
            actions = {a: env.action_space(a).sample(mask=obs[a]["action_mask"]) for a in env.agents}
            obs, rewards, *_ = env.step(actions)
            trace.append(np.concatenate([o["observation"] for o in obs.values()] + [list(rewards.values())]))
        return trace

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    fixed = [tactical.parallel_env(scenario="a2a-3v3").reset(seed=s)[0]["F-16_01"]["observation"] for s in (0, 1)]
    np.testing.assert_array_equal(fixed[0], fixed[1])     # constant start locations: the paper's setting


@pytest.mark.parametrize("scenario", ["a2a-3v3", "a2g-3v2"])
def test_rule_based_f16s_beat_a_random_policy_by_a_wide_margin(scenario):
    rules = first_episodes(TacticalVecEnv(scenario, 100), "rules")
    random = first_episodes(TacticalVecEnv(scenario, 100), "random")
    assert rules["enemy_hit"].mean() > max(2 * random["enemy_hit"].mean(), random["enemy_hit"].mean() + 200)
    assert (rules["enemy_hit"] + rules["own_hit"]).mean() > (random["enemy_hit"] + random["own_hit"]).mean() + 200
