"""Simulated data collection: a Franka Panda counts coloured balls on a table (MuJoCo, dm_control composer).

Paper, Supplementary Material "Data collection"; see docs/simulation.md.
"""

import os

# Headless offscreen rendering; must be set before dm_control is imported.
os.environ.setdefault("MUJOCO_GL", "egl")
# Mesa's CPU renderer (llvmpipe) would start one render thread per core in every process; the dataset generator
# already runs one recorder process per core, where extra threads only contend (measured in docs/simulation.md).
os.environ.setdefault("LP_NUM_THREADS", "1")
# Mesa's EGL (llvmpipe) and Triton (pulled in by torchvision) each load their own LLVM: importing torchvision
# AFTER dm_control has set up EGL crashes the process (segmentation fault). A process that needs both, like
# `repro figures` and the test suite, imports torch and torchvision first; the dataset workers never need them.

from repro.sim.camera import D435I_COLOR, CameraIntrinsics, project_points  # noqa: E402
from repro.sim.episode import CountingRecorder, EpisodeRecord  # noqa: E402

__all__ = ["D435I_COLOR", "CameraIntrinsics", "CountingRecorder", "EpisodeRecord", "project_points"]
