name: training2
description: >
  Training world 2: a wider hall split by two partial walls, with five goals spread around it.
  Trials start from random free poses and drive to one random goal.
arena: {min: [0.0, 0.0], max: [24.0, 16.0], walls: true}
obstacles:
  - {type: box, center: [8.0, 5.0], size: [0.3, 10.0]}
  - {type: box, center: [16.0, 11.0], size: [0.3, 10.0]}
  - {type: cylinder, center: [4.0, 12.0], radius: 0.7}
  - {type: box, center: [20.0, 4.0], size: [1.5, 1.5], yaw: 0.7}
goals:
  a: [3.0, 3.0]
  b: [5.0, 14.0]
  c: [12.0, 8.0]
  d: [20.0, 14.0]
  e: [21.5, 1.5]
start:
  pose: [12.0, 8.0, 0.0]
  jitter: [11.0, 7.0, 3.14159]
task:
  random: 1
