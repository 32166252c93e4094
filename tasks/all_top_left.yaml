# Move all five objects to the top-left region of the table (the bundled demo world).
name: all_top_left
description: Move every object to the top-left region of the table, arranged next to each other.
objects:
  cable: ../demos/objects/cable.mp4
  cow: ../demos/objects/cow.mp4
  cube: ../demos/objects/cube.mp4
  marker: ../demos/objects/marker.mp4
  phone: ../demos/objects/phone.mp4
negatives:
  - ../demos/objects/hand_only.mp4
demonstrations:
  - ../demos/all_top_left/*.mp4
relevance_px: 10
