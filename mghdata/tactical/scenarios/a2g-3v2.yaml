# Air-to-ground 3-2 (paper §5.2): a2g-3v3 without F-16_02, so one intelligent agent.
name: a2g-3v2
description: F-22 commander + one F-16 agent vs two ZSU-23-4 and an SA-8 (a2g-3v3 without F-16_02)
based_on: a2g-3v3
remove: [F-16_02]
