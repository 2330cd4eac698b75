# Air-to-ground 3-3 (paper §5.2, Figure 4): an F-22 commander and two F-16 intelligent agents
# against three ground defences. The two ZSU-23-4 face south, toward the attackers' approach; the
# way to kill one is to come from behind, outside its sight sector, where its turret cannot be laid
# in time. The SA-8 sees all round; against it the defence is jammer and chaff.
name: a2g-3v3
description: F-22 commander + two F-16 agents vs two ZSU-23-4 and an SA-8
max_steps: 250
randomise: {position_m: 3000, heading_deg: 20, altitude_m: 500}
defaults:
  F-16: &f16_a2g {radar_weapon: {type: AGM-R, rounds: 4}, ir_weapon: {type: AGM-IR, rounds: 4}}
entities:
  - {name: F-22, side: blue, platform: F-22, behaviour: "mghdata.tactical.behaviours:CommanderRules",
     start: {x: 0, y: -5000, alt: 9000, heading_deg: 0, speed: 260, radar: true, route: true},
     route: [[0, 15000, 9000]]}
  - {name: F-16_01, side: blue, platform: F-16, intelligent: true, overrides: *f16_a2g,
     behaviour: "mghdata.tactical.behaviours:F16Rules",
     start: {x: -14000, y: 10000, alt: 2000, heading_deg: 0, speed: 280, radar: true, route: true},
     route: [[-14000, 30000, 2000]]}
  - {name: F-16_02, side: blue, platform: F-16, intelligent: true, overrides: *f16_a2g,
     behaviour: "mghdata.tactical.behaviours:F16Rules",
     start: {x: 14000, y: 10000, alt: 2000, heading_deg: 0, speed: 280, radar: true, route: true},
     route: [[14000, 30000, 2000]]}
  - {name: ZSU-23-4_1, side: red, platform: ZSU-23-4, behaviour: "mghdata.tactical.behaviours:GroundDefenceRules",
     start: {x: -8000, y: 30000, alt: 0, heading_deg: 180, radar: true}}
  - {name: ZSU-23-4_2, side: red, platform: ZSU-23-4, behaviour: "mghdata.tactical.behaviours:GroundDefenceRules",
     start: {x: 8000, y: 30000, alt: 0, heading_deg: 180, radar: true}}
  - {name: SA-8, side: red, platform: SA-8, behaviour: "mghdata.tactical.behaviours:GroundDefenceRules",
     start: {x: 0, y: 45000, alt: 0, heading_deg: 180, radar: true}}
