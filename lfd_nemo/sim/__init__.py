"""The MuJoCo demo world (extra `sim`): scenes, scripted hand and robot, rendering, ground truth.

- `scene.py`: MJCF of the tabletop and bin scenes, object names, camera.
- `world.py`: a steppable scene with the mocap hand (or robot gripper) and grasping.
- `motion.py`: smooth scripted hand paths and pick / carry / place actions.
- `scripts.py`: what happens in each bundled video.
- `render.py`: RGB frames, the camera model, per-frame ground truth from segmentation.
- `dataset.py`: the list of bundled videos and rendering them to mp4 + JSON.
- `env.py`: a Gymnasium env over the tabletop (`lfd_nemo/Tabletop-v0`) and a scripted policy.
- `contact.py`: contact sheets of the rendered videos (`docs/contact_*.png`).
- `gl.py`: the headless GL backend and the "no GL backend" error.

Importing this package does not import mujoco; the submodules do (through `gl.py`, which
picks a headless backend first).
"""
