"""The MuJoCo Menagerie Panda, without the simulator: its model file (`panda_model_path`) and its arm joints'
limits (`panda_joint_limits`), read from the compiled model (`jnt_range`), the model the simulator records with
(`repro.sim.robot`, which re-exports these) and the one that `repro check-data` and the training data's reader
hold recorded joint angles to (`repro.data.reader`).

Importing `mujoco` sets up nothing to render with; the simulator's EGL context is `dm_control`'s
(repro/sim/__init__.py), so this module may be used before or after torch and torchvision are imported.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

MENAGERIE_ROBOT = "franka_emika_panda"
ARM_JOINT_NAMES = tuple(f"joint{i}" for i in range(1, 8))


class MenagerieModelError(RuntimeError):
    """The Panda model could not be obtained from MuJoCo Menagerie."""


def panda_model_path() -> Path:
    """Path of the Menagerie Panda XML, downloaded on first use; offline machines need MENAGERIE_ROOT."""
    import mujoco_menagerie

    from repro.config import menagerie_root

    try:
        cache = mujoco_menagerie.Cache(root=menagerie_root())
        return Path(mujoco_menagerie.get(MENAGERIE_ROBOT).xml("panda", cache))
    except (mujoco_menagerie.MenagerieError, OSError) as err:
        raise MenagerieModelError(
            f"could not obtain the {MENAGERIE_ROBOT!r} model from MuJoCo Menagerie ({err}). Without network "
            "access, set MENAGERIE_ROOT to a local copy of mujoco_menagerie (the folder that contains "
            f"{MENAGERIE_ROBOT}/), e.g. MENAGERIE_ROOT=../shared/menagerie."
        ) from err


def panda_joint_limits() -> np.ndarray:
    """(7, 2) lower and upper limits in radians of the Panda's arm joints joint1..joint7 (the order the dataset
    records them in), the compiled Menagerie model's `jnt_range`. Read once per process and model file."""
    return _joint_limits(str(panda_model_path())).copy()


@functools.lru_cache(maxsize=4)
def _joint_limits(xml: str) -> np.ndarray:
    import mujoco

    model = mujoco.MjModel.from_xml_path(xml)
    limits = np.array([model.jnt_range[model.joint(name).id] for name in ARM_JOINT_NAMES], dtype=np.float64)
    limits.setflags(write=False)
    return limits
