# A positive control for the frames (docs/simulation.md, "Views"): the paper's dataset, the same collection log,
# counts, splits and lab, with the wrist camera 0.25-0.35 m from the visited ball instead of 0.55-0.75 m, so the
# visited ball is about twice as wide in the frame and fewer neighbours share it. A condition of its own beside
# the twin, written by `repro simulate dataset=closeup`; the count is never written into a scene. Train it in an
# MLflow experiment of its own, e.g. `repro train dataset=closeup experiment_name=repro-closeup ...`.
defaults:
  - paper
  - _self_
name: closeup
view_distance_m: [0.25, 0.35]
out_dir: ${runs_dir:}/data/sim-closeup-${.conditions}
