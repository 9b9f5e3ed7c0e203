# A tiny simulated set for CI smoke runs: every count 1..10 present, small frames.
name: tiny
simulated: true
out_dir: ${runs_dir:}/data/tiny
seed: 0
width: 160
height: 120
distribution: zipf
max_count: 10
total: 40        # a target: the Zipf shape rescaled to 40, with at least 2 sequences per count (one validation,
                 # one training), gives 14, 7, 5, 3, 3, 2, 2, 2, 2, 2 = 42 sequences (repro.data.splits.sequence_counts)
jpeg_quality: 95
conditions: as_recorded   # the lab's light and placements follow a synthetic log's clock (docs/simulation.md)
view_distance_m: null     # null: the simulator's defaults (the values paper.yaml spells out)
layouts: null
