# Move the toy cow to the top centre of the table (the bundled demo world).
name: cow_top
description: Move the cow to the top centre of the table; leave the other objects where they are.
objects:
  cable: ../demos/objects/cable.mp4
  cow: ../demos/objects/cow.mp4
  cube: ../demos/objects/cube.mp4
  marker: ../demos/objects/marker.mp4
  phone: ../demos/objects/phone.mp4
negatives:
  - ../demos/objects/hand_only.mp4
demonstrations:
  - ../demos/cow_top/*.mp4
relevance_px: 10
