"""Simulated data collection: a Franka Panda counts coloured balls on a table (MuJoCo, dm_control composer).

Paper, Supplementary Material "Data collection"; see docs/simulation.md.
"""

import os

# Headless offscreen rendering; must be set before dm_control is imported.
os.environ.setdefault("MUJOCO_GL", "egl")
# Mesa's CPU renderer (llvmpipe) would start one render thread per core in every process; the dataset generator
# already runs one recorder process per core, where extra threads only contend (measured in docs/simulation.md).
os.environ.setdefault("LP_NUM_THREADS", "1")

from repro.sim.camera import D435I_COLOR, CameraIntrinsics, project_points  # noqa: E402
from repro.sim.episode import CountingRecorder, EpisodeRecord  # noqa: E402

__all__ = ["D435I_COLOR", "CameraIntrinsics", "CountingRecorder", "EpisodeRecord", "project_points"]
