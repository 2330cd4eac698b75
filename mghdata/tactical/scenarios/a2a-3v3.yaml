# Air-to-air 3-3 (paper §5.2, Figure 3): an F-22 commander and two F-16 intelligent agents
# against three enemy fighters. Positions: x east, y north, alt above ground, metres.
# heading_deg is a compass heading. The F-22 sees the enemy first with its long-range radar and
# assigns targets to the wingmen by datalink; the enemy rules have no defence against IR missiles.
name: a2a-3v3
description: F-22 commander + two F-16 agents vs three enemy fighters
max_steps: 250            # paper §5.2: episode horizon 250 steps per agent
randomise: {position_m: 5000, heading_deg: 20, altitude_m: 1000}   # used with random_start=True
entities:
  - {name: F-22, side: blue, platform: F-22, behaviour: "mghdata.tactical.behaviours:CommanderRules",
     start: {x: 0, y: -20000, alt: 10000, heading_deg: 0, speed: 260, radar: true, route: true},
     route: [[0, 30000, 10000]]}
  - {name: F-16_01, side: blue, platform: F-16, intelligent: true,
     behaviour: "mghdata.tactical.behaviours:F16Rules",
     start: {x: -3000, y: 0, alt: 8000, heading_deg: 0, speed: 280, radar: true, route: true},
     route: [[-3000, 70000, 8000]]}
  - {name: F-16_02, side: blue, platform: F-16, intelligent: true,
     behaviour: "mghdata.tactical.behaviours:F16Rules",
     start: {x: 3000, y: 0, alt: 8000, heading_deg: 0, speed: 280, radar: true, route: true},
     route: [[3000, 70000, 8000]]}
  - {name: MiG-29_1, side: red, platform: MiG-29, behaviour: "mghdata.tactical.behaviours:EnemyFighterRules",
     start: {x: -5000, y: 80000, alt: 8000, heading_deg: 180, speed: 270, radar: true, route: true},
     route: [[-5000, 0, 8000]]}
  - {name: MiG-29_2, side: red, platform: MiG-29, behaviour: "mghdata.tactical.behaviours:EnemyFighterRules",
     start: {x: 0, y: 82000, alt: 9000, heading_deg: 180, speed: 270, radar: true, route: true},
     route: [[0, 0, 9000]]}
  - {name: MiG-29_3, side: red, platform: MiG-29, behaviour: "mghdata.tactical.behaviours:EnemyFighterRules",
     start: {x: 5000, y: 80000, alt: 8000, heading_deg: 180, speed: 270, radar: true, route: true},
     route: [[5000, 0, 8000]]}
