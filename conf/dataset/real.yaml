# The real recordings (OSF `ball_data_collection.zip`) with the official split CSVs.
# Unzip so that $REPRO_REAL_DATA/ball_data_collection/1_balls/... exists and copy the official
# data/Tools_script/*.csv to $REPRO_REAL_DATA/Tools_script/.
name: real
simulated: false
out_dir: ${oc.env:REPRO_REAL_DATA,${runs_dir:}/data/real}
max_count: 10
