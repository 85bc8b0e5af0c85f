name: scenario2
description: >
  Evaluation scenario 2: each goal sits behind an obstacle as seen from the start, so the
  operator must drive around them. The intended goal is c throughout; c is sheltered on its
  east and south sides, so the way in is around the shelter's north end.
arena: {min: [0.0, -17.0], max: [19.0, -1.0], walls: true}
obstacles:
  - {type: box, center: [6.8, -12.6], size: [0.5, 2.4]}
  - {type: box, center: [9.0, -10.0], size: [0.5, 2.4]}
  # c's shelter: an east wall and a south wall
  - {type: box, center: [6.6, -5.8], size: [0.3, 2.8]}
  - {type: box, center: [4.8, -7.2], size: [3.9, 0.3]}
  - {type: cylinder, center: [12.5, -3.0], radius: 0.45}
  - {type: cylinder, center: [13.0, -14.5], radius: 0.45}
goals:
  a: [4.60, -13.30]
  b: [6.87, -9.14]
  c: [4.70, -4.81]
start:
  pose: [15.2, -9.2, 3.05]
task:
  goals: [c]
