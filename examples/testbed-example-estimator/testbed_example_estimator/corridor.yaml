name: example-corridor
description: >
  A world shipped by the example plugin: a 20 m x 6 m corridor with a pillar in the middle and
  two goals at the far end, one each side of it.
arena: {min: [0.0, 0.0], max: [20.0, 6.0], walls: true}
obstacles:
  - {type: cylinder, center: [12.0, 3.0], radius: 0.6}
goals:
  left: [18.0, 4.5]
  right: [18.0, 1.5]
start:
  pose: [2.0, 3.0, 0.0]
task:
  goals: [left]
