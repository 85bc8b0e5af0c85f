name: unseen4
description: >
  Evaluation-only world, never used for training: estimators are scored here with models
  trained in other worlds. A 20 m x 16 m warehouse with four goals (the training worlds have
  three or five): three shelving racks in the east half, an L-shaped office partition in the
  north-west corner, pallets and roof pillars. Goals b and c sit in neighbouring aisles
  behind the rack ends, in a similar direction from the start; a is inside the office,
  reached round its north-east end; d is at the loading dock. The operator drives from a
  fixed start to a random first goal, then on reaching it to a random second one.
arena: {min: [0.0, 0.0], max: [20.0, 16.0], walls: true}
obstacles:
  # shelving racks (north-south), aisles 2.5 m wide between them
  - {type: box, center: [9.0, 9.0], size: [1.0, 8.0], height: 2.0}
  - {type: box, center: [12.5, 9.0], size: [1.0, 8.0], height: 2.0}
  - {type: box, center: [16.0, 9.0], size: [1.0, 8.0], height: 2.0}
  # L-shaped office partition: south wall and east wall, open to the north-east
  - {type: box, center: [2.75, 10.0], size: [5.5, 0.2]}
  - {type: box, center: [5.4, 11.75], size: [0.2, 3.7]}
  # pallets
  - {type: box, center: [5.5, 4.5], size: [1.2, 1.0], yaw: 0.3}
  - {type: box, center: [17.5, 4.0], size: [1.2, 1.2]}
  - {type: box, center: [11.5, 2.6], size: [2.0, 1.0]}
  # roof pillars
  - {type: cylinder, center: [7.0, 13.5], radius: 0.3, height: 3.0}
  - {type: cylinder, center: [14.25, 3.2], radius: 0.3, height: 3.0}
goals:
  a: [2.2, 12.8]
  b: [10.75, 11.0]
  c: [14.25, 11.6]
  d: [18.3, 1.8]
start:
  pose: [2.0, 2.0, 0.6]
task:
  random: 2
  switch: reach
