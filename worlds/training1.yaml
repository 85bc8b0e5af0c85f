name: training1
description: >
  Training world 1: a square room with three goals along the far side and a few obstacles.
  Trials start from random free poses and drive to one random goal.
arena: {min: [0.0, 0.0], max: [16.0, 14.0], walls: true}
obstacles:
  - {type: box, center: [5.0, 6.0], size: [1.5, 1.0]}
  - {type: cylinder, center: [11.0, 7.0], radius: 0.6}
  - {type: box, center: [11.0, 2.5], size: [3.0, 0.4], yaw: 0.4}
goals:
  a: [3.0, 11.5]
  b: [8.0, 12.0]
  c: [13.0, 11.0]
start:
  pose: [8.0, 4.0, 1.57]
  jitter: [7.0, 3.5, 3.14159]
task:
  random: 1
