name: scenario4
description: >
  Evaluation scenario 4: five goals spread over a large area with scattered obstacles. The
  operator drives to a random first goal, then on reaching it to a random second one.
arena: {min: [10.0, -10.0], max: [32.0, 2.5], walls: true}
obstacles:
  - {type: box, center: [18.0, -3.0], size: [1.2, 1.2]}
  - {type: cylinder, center: [25.5, -3.6], radius: 0.6}
  - {type: box, center: [16.0, -6.5], size: [2.0, 0.6], yaw: 0.2}
  - {type: box, center: [26.5, 1.2], size: [1.5, 0.5]}
  - {type: cylinder, center: [22.0, -5.0], radius: 0.4}
goals:
  a: [13.38, -0.07]
  b: [23.12, -1.37]
  c: [29.21, -0.73]
  d: [27.86, -6.04]
  e: [20.09, -7.52]
start:
  pose: [12.1, -2.7, -0.1]
task:
  random: 2
  switch: reach
