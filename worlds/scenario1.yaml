name: scenario1
description: >
  Evaluation scenario 1, the simplest: an open area with three goals in a row ahead of the
  robot. The operator heads for b and switches to a midway along.
arena: {min: [20.0, 2.0], max: [38.0, 17.0], walls: true}
obstacles:
  - {type: cylinder, center: [35.5, 6.5], radius: 0.5}
  - {type: box, center: [22.5, 6.0], size: [1.2, 1.2], yaw: 0.3}
  - {type: box, center: [31.5, 15.8], size: [3.0, 0.6]}
goals:
  a: [24.44, 12.73]
  b: [29.08, 12.85]
  c: [33.76, 12.60]
start:
  pose: [28.7, 5.3, 1.55]
task:
  goals: [b, a]
  switch: 0.5
