# Put the toy cow to the right of the red cube, wherever the cube stands (the bundled demo
# world): a relational goal, its frame is the cube's detection (docs/specs.md, "Goal frames").
name: cow_right_of_cube
description: Put the cow next to the cube, on its right; the cube stands somewhere else in every demo and is not moved.
objects:
  cable: ../demos/objects/cable.mp4
  cow: ../demos/objects/cow.mp4
  cube: ../demos/objects/cube.mp4
  marker: ../demos/objects/marker.mp4
  phone: ../demos/objects/phone.mp4
negatives:
  - ../demos/objects/hand_only.mp4
demonstrations:
  - ../demos/cow_right_of_cube/*.mp4
relevance_px: 10
