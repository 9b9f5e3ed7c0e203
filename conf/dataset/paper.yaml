# The paper's dataset (Supplementary, "Data collection"): 1188 sequences, Zipf counts 405..40 for 1..10 balls,
# 640x480 wrist-camera frames. `repro simulate` records it; training reads it from `out_dir`.
name: paper
simulated: true
out_dir: ${runs_dir:}/data/sim        # holds ball_data_collection/ and Tools_script/
seed: 0
width: 640
height: 480
distribution: zipf                    # zipf (paper) | balanced (the paper's suggested control)
max_count: 10                         # > 10: counts beyond the paper's range
total: null                           # null: the paper's 1188 sequences
jpeg_quality: 95
