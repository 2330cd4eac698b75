# Platforms and weapons of the tactical simulator (mghdata.tactical).
#
# Units: metres, seconds, m/s; angles in DEGREES here (radians in code). Headings in scenario
# files are compass headings (0 = north, clockwise); the code works in ENU yaw.
#
# Where the numbers come from: the paper (../shared/seeds/001_..., §3-§5) names the entities
# (F-22, F-16, ZSU-23-4), the weapon kinds (radar and IR missiles, the IR missile shorter-ranged),
# the countermeasures (chaff, jammer) and the tactics that win (IR inside its range; attacking the
# ZSU-23-4 from behind, out of its sight, because its turret cannot be laid in time). It gives no
# figures: FIVE's models are HAVELSAN's. Every value below is therefore OUR choice: round public
# figures where they exist ("public"), or a value picked so that the paper's tactics are the ones
# that work in this simulator ("tuned"). They are toy models, not performance data.
#
# A scenario may add platforms/weapons of its own or override fields of one entity (see scenarios/).

weapons:
  AIM-120:
    guidance: radar           # radar-guided: defeatable by chaff and jamming (sim config: p_chaff, p_jam)
    homing: active            # fire-and-forget (public); the default for every missile
    targets: air
    max_range_m: 40000        # public: 50-100+ km quoted; 40 km keeps a 35 s flight inside the 250-step episode
    min_range_m: 1000
    speed_m_s: 1200           # public: about Mach 4
    max_flight_s: 45
    max_g: 35                 # public order of magnitude for an AAM
    fuse_radius_m: 20
    pk: [0.90, 0.85, 0.75, 0.60, 0.40]   # P(hit | intercept) at launch range 0, 1/4, 1/2, 3/4, 1 x max_range (tuned)
    damage: [0.10, 0.20, 0.70]           # P(+1, +2, +3 damage levels) on a hit (tuned)
    interval_s: 3             # shortest time between two launches (tuned)
  AIM-9:
    guidance: ir              # IR: chaff and jammer do nothing (paper: no defence against IR)
    targets: air
    max_range_m: 12000        # public: 10-35 km quoted; shorter than the radar missile as the paper says
    min_range_m: 500
    speed_m_s: 900
    max_flight_s: 20
    max_g: 40
    fuse_radius_m: 15
    pk: [0.90, 0.88, 0.82, 0.72, 0.55]
    damage: [0.15, 0.25, 0.60]
    interval_s: 2
  R-27R:
    guidance: radar
    homing: semi_active       # needs the launcher's radar lock until impact (public: R-27R is SARH)
    targets: air
    max_range_m: 35000        # public: 50-70 km quoted, scaled as AIM-120
    min_range_m: 1000
    speed_m_s: 1000
    max_flight_s: 45
    max_g: 30
    fuse_radius_m: 20
    pk: [0.85, 0.80, 0.70, 0.55, 0.35]
    damage: [0.10, 0.20, 0.70]
    interval_s: 3
  R-73:
    guidance: ir
    targets: air
    max_range_m: 10000        # public: up to 30 km quoted; shorter than R-27R
    min_range_m: 500
    speed_m_s: 800
    max_flight_s: 20
    max_g: 40
    fuse_radius_m: 15
    pk: [0.90, 0.88, 0.82, 0.72, 0.55]
    damage: [0.15, 0.25, 0.60]
    interval_s: 2
  AGM-R:
    # A short-range radar-guided air-to-ground missile. Its range is below the ZSU-23-4's gun
    # range on purpose (tuned): the paper's attacker must enter the gun's envelope, so where it
    # enters from (the front sector or behind) decides the fight.
    guidance: radar
    targets: ground
    max_range_m: 2500
    min_range_m: 300
    speed_m_s: 600
    max_flight_s: 10
    max_g: 20
    fuse_radius_m: 15
    pk: [0.90, 0.88, 0.85, 0.80, 0.70]
    damage: [0.10, 0.20, 0.70]
    interval_s: 2
  AGM-IR:
    guidance: ir
    targets: ground
    max_range_m: 2000         # shorter than AGM-R, as IR is shorter than radar in the paper
    min_range_m: 300
    speed_m_s: 500
    max_flight_s: 10
    max_g: 20
    fuse_radius_m: 15
    pk: [0.92, 0.90, 0.88, 0.85, 0.75]
    damage: [0.10, 0.20, 0.70]
    interval_s: 2
  9M33:
    # SA-8 surface-to-air missile: radar command guidance, so chaff and jamming work on it.
    guidance: radar
    homing: semi_active       # command-guided: lost when the SA-8's radar loses the target
    targets: air
    max_range_m: 10000        # public: about 10 km
    min_range_m: 1500
    speed_m_s: 800
    max_flight_s: 25
    max_g: 25
    fuse_radius_m: 20
    pk: [0.80, 0.75, 0.65, 0.55, 0.40]
    damage: [0.20, 0.30, 0.50]
    interval_s: 6
  23mm-gun:
    # ZSU-23-4 burst: radar-directed, resolved in the step it is fired (no missile), +1 damage a hit.
    # Fires only with the turret laid within aim_tolerance_deg of the target and the target inside
    # the firing sector (platform fire_sector_half_deg).
    guidance: radar
    kind: gun
    targets: air
    max_range_m: 3000         # public: 2.5 km effective, 7 km maximum; 3 km slant (tuned, > AGM-R range)
    min_range_m: 0
    aim_tolerance_deg: 5
    pk: [0.60, 0.50, 0.40, 0.30, 0.20]   # P(hit) of a one-second burst at range 0 .. max_range (tuned)
    damage: [1.0, 0.0, 0.0]
    interval_s: 1

platforms:
  F-22:
    kind: air
    speed_m_s: [150, 450]
    cruise_m_s: 260
    accel_m_s2: 15
    turn_rate_deg_s: 15
    max_g: 9
    climb_m_s: 100
    altitude_m: [100, 16000]
    rcs_factor: 0.25          # stealth: detection range against it x0.25 (RCS^(1/4) scaling; tuned)
    ir_signature: 0.8
    radar: {range_m: 120000, half_fov_deg: 60, pd: 0.95}   # "long-range advanced radar" (paper §5.2)
    ir: {range_m: 15000, half_fov_deg: 60}
    jammer: true
    chaff: 30
    radar_weapon: {type: AIM-120, rounds: 6}
    ir_weapon: {type: AIM-9, rounds: 2}
  F-16:
    kind: air
    speed_m_s: [150, 400]
    cruise_m_s: 280
    accel_m_s2: 15            # about 1.5 g along the path
    turn_rate_deg_s: 15       # sustained-turn order of magnitude; also limited by max_g / speed
    max_g: 9                  # public
    climb_m_s: 100
    altitude_m: [100, 15000]
    rcs_factor: 1.0
    ir_signature: 1.0
    radar: {range_m: 60000, half_fov_deg: 60, pd: 0.90}    # APG-68 class, against a fighter
    ir: {range_m: 18000, half_fov_deg: 60}                 # IRST/seeker, tail-on; head-on x ir_front_factor
    jammer: true
    chaff: 30                 # public: ALE-40 holds 30 cartridges
    radar_weapon: {type: AIM-120, rounds: 4}
    ir_weapon: {type: AIM-9, rounds: 2}
  MiG-29:
    kind: air
    speed_m_s: [150, 400]
    cruise_m_s: 270
    accel_m_s2: 15
    turn_rate_deg_s: 15
    max_g: 9
    climb_m_s: 100
    altitude_m: [100, 15000]
    rcs_factor: 1.0
    ir_signature: 1.0
    radar: {range_m: 50000, half_fov_deg: 60, pd: 0.90}
    ir: {range_m: 10000, half_fov_deg: 60}    # an older seeker than the F-16's (tuned)
    jammer: true
    chaff: 30
    radar_weapon: {type: R-27R, rounds: 2}
    ir_weapon: {type: R-73, rounds: 4}
  ZSU-23-4:
    kind: ground
    rcs_factor: 0.5           # ground clutter: an aircraft radar sees it at half the air-to-air range
    ir_signature: 0.35
    # Gun Dish radar searching in a sector about the hull's heading only (tuned: the paper's
    # "sight area"); an attacker behind it is neither seen nor shot at.
    radar: {range_m: 8000, half_fov_deg: 60, pd: 0.90}
    turret_slew_deg_s: 20     # tuned slow: the paper's turret "cannot be deployed properly" in time
    fire_sector_half_deg: 60
    radar_weapon: {type: 23mm-gun, rounds: 40}
  SA-8:
    kind: ground
    rcs_factor: 0.5
    ir_signature: 0.5
    radar: {range_m: 25000, half_fov_deg: 180, pd: 0.90}   # public: about 30 km search; all round
    radar_weapon: {type: 9M33, rounds: 4}
