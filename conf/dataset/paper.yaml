# The paper's dataset (Supplementary, "Data collection"): 1188 sequences, Zipf counts 405..40 for 1..10 balls,
# 640x480 wrist-camera frames. `repro simulate` replays the real collection log (the official split CSVs): one
# simulated twin per real recording, same sample_id, count, times and splits (docs/simulation.md).
name: paper
simulated: true
conditions: as_recorded               # as_recorded | shuffled | fixed: the lab's light and placements (docs/simulation.md)
out_dir: ${runs_dir:}/data/sim-${.conditions}   # holds ball_data_collection/ and Tools_script/
seed: 0
width: 640
height: 480
distribution: zipf                    # zipf (paper) | balanced (the paper's suggested control); not zipf: a synthetic log
max_count: 10                         # > 10: counts beyond the paper's range (synthetic log)
total: null                           # null: the paper's 1188 sequences (another total: a synthetic log)
jpeg_quality: 95
fixed_sample_id: null                 # conditions=fixed: whose lab conditions all get (null: the log's middle recording)
view_distance_m: [0.55, 0.75]         # wrist camera to the visited ball, drawn per visit (docs/simulation.md, "Views")
layouts: {scattered: 1.0, row: 1.0, grid: 1.0, cluster: 1.0}   # layout families and their weights
sample_ids: []                        # record only these recordings (e.g. regenerate one alone)
