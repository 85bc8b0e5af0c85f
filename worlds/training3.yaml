name: training3
description: >
  Training world 3: a cluttered yard whose five goals are tucked into alcoves and behind walls
  opening in different directions, so routes bend and goals hide behind one another.
  Trials start from random free poses and drive to one random goal.
arena: {min: [0.0, 0.0], max: [22.0, 18.0], walls: true}
obstacles:
  # a: an alcove opening south
  - {type: box, center: [2.3, 14.6], size: [0.3, 2.4]}
  - {type: box, center: [4.9, 14.6], size: [0.3, 2.4]}
  - {type: box, center: [3.6, 15.9], size: [2.9, 0.3]}
  # b: behind a long wall, reached round either end
  - {type: box, center: [11.0, 12.6], size: [6.0, 0.3]}
  # c: an alcove opening east
  - {type: box, center: [18.8, 11.3], size: [2.6, 0.3]}
  - {type: box, center: [18.8, 8.7], size: [2.6, 0.3]}
  - {type: box, center: [17.6, 10.0], size: [0.3, 2.9]}
  # d: behind an angled wall
  - {type: box, center: [14.2, 4.6], size: [3.2, 0.3], yaw: 0.5}
  # e: behind a pair of pillars
  - {type: cylinder, center: [6.8, 5.6], radius: 0.5}
  - {type: cylinder, center: [7.6, 4.3], radius: 0.5}
  # clutter in the middle
  - {type: box, center: [10.0, 8.0], size: [2.0, 1.0], yaw: 0.3}
  - {type: cylinder, center: [14.5, 8.5], radius: 0.6}
goals:
  a: [3.6, 14.8]
  b: [11.0, 15.0]
  c: [18.9, 10.0]
  d: [15.3, 2.6]
  e: [5.6, 3.6]
start:
  pose: [11.0, 9.5, 0.0]
  jitter: [10.0, 8.0, 3.14159]
task:
  random: 1
