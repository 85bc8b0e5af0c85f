name: scenario3
description: >
  Evaluation scenario 3: three sub-areas in sequence, joined by doorways. A wall separates
  the start from a, so the shortest path to a is about twice the straight line. The operator
  visits a, then b, then c.
arena: {min: [2.0, -23.0], max: [25.0, -7.0], walls: true}
obstacles:
  # Doorways and gaps are 1.8 m wide (0.9 m of free corridor once inflated by the robot radius).
  # area 1 (start, a): the wall between the start and a, ending 1.8 m above the next wall
  - {type: box, center: [20.1, -10.3], size: [0.2, 6.6]}
  # area 1 | areas 2 and 3: wall along y = -15.5 with a doorway at x 22.4..24.2
  - {type: box, center: [12.2, -15.5], size: [20.4, 0.2]}
  - {type: box, center: [24.6, -15.5], size: [0.8, 0.2]}
  # area 2 (b) | area 3 (c): wall along x = 18.5 with a doorway at y -23.0..-21.2
  - {type: box, center: [18.5, -18.35], size: [0.2, 5.7]}
  # area 3 (c): a partition from the south wall, open at its north end, and clutter
  - {type: box, center: [11.5, -20.2], size: [0.2, 5.6]}
  - {type: cylinder, center: [14.5, -17.5], radius: 0.5}
  - {type: box, center: [8.0, -17.0], size: [1.0, 1.0], yaw: 0.5}
goals:
  a: [21.98, -11.48]
  b: [21.30, -17.37]
  c: [4.68, -20.19]
start:
  pose: [18.3, -10.0, -1.60]
task:
  goals: [a, b, c]
