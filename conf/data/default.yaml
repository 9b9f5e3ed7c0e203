# The LightningDataModule's settings (repro.data.datamodule.CountingDataModule).
_target_: repro.data.datamodule.CountingDataModule   # instantiated with these keys and `seed`
root: ${dataset.out_dir}/ball_data_collection
splits_dir: ${dataset.out_dir}/Tools_script
cache_dir: ${runs_dir:}/cache
image_size: 224          # square frames in the training cache (paper: 224); profiles lower it on CPUs
fraction: 1.0            # training data: 1.0 / 0.5 / 0.1 -> official train / train_50 / train_10 CSVs
curriculum: random       # random | easy_to_hard | hard_to_easy (official: fixed sorted order, no shuffling)
joint_shuffle: false     # Table 1's "Joint Shuffle" column (E4-E6, E10-E12)
joint_shuffle_mode: across_batch   # across_batch (paper text, Fig. 3a) | within_sequence (official code)
joint_indices: [0, 5]    # Franka joint1 and joint6 (paper, Methods "Motor encoder")
max_len: ${add:${dataset.max_count},1}   # padded sequence length: 11 for counts up to 10
batch_size: 32
num_workers: 0
order_seed: 42           # fixed row order of the CSVs before sampling (official: 42 for every run)
train_limit: null        # use only the first N training sequences (tiny overfitting checks)
