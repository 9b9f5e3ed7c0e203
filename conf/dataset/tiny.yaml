# A tiny simulated set for CI smoke runs: every count 1..10 present, small frames.
name: tiny
simulated: true
out_dir: ${runs_dir:}/data/tiny
seed: 0
width: 160
height: 120
distribution: zipf
max_count: 10
total: 40
jpeg_quality: 95
conditions: as_recorded   # the lab's light and placements follow a synthetic log's clock (docs/simulation.md)
