"""Headless OpenGL for MuJoCo: pick a backend before `mujoco` is imported, fail clearly.

MuJoCo reads `MUJOCO_GL` once, when it is first imported, so every module of `lfd_nemo.sim`
imports mujoco through `import_mujoco()`.
"""

from __future__ import annotations

import os
import warnings
from types import ModuleType

from lfd_nemo.errors import InputError

_FIX = (
    "install EGL (Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri, see "
    "scripts/install.sh) or OSMesa (libosmesa6) and set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
)


def import_mujoco() -> ModuleType:
    """Import mujoco with a headless backend (`MUJOCO_GL=egl` unless set or a display exists).

    Raises:
        InputError: mujoco is not installed or rejects the configured backend.
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"
    try:
        import mujoco
    except ImportError as err:
        if err.name == "mujoco":
            raise InputError(
                "MuJoCo is not installed: install the 'sim' extra: pip install -e '.[sim]'"
            ) from None
        raise InputError(f"no usable OpenGL backend for MuJoCo ({err}): {_FIX}") from None
    except Exception as err:  # mujoco raises RuntimeError on a bad MUJOCO_GL value
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise InputError(f"no usable OpenGL backend for MuJoCo ({msg}): {_FIX}") from None
    return mujoco


def make_renderer(model: object, height: int, width: int) -> object:
    """A `mujoco.Renderer`, or an InputError naming the missing GL backend.

    Raises:
        InputError: no OpenGL context could be created (no EGL/OSMesa/display).
    """
    mujoco = import_mujoco()
    try:
        with warnings.catch_warnings():  # glfw warns (on stderr) before it fails
            warnings.simplefilter("ignore")
            return mujoco.Renderer(model, height, width)
    except Exception as err:
        backend = os.environ.get("MUJOCO_GL", "glfw")
        msg = str(err).splitlines()[0][:100] if str(err) else type(err).__name__
        raise InputError(
            f"cannot create an OpenGL context with MUJOCO_GL={backend} ({msg}): {_FIX}"
        ) from None
