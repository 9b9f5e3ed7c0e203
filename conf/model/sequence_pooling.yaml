# Sequence-pooling classifier (Supplementary "Baseline models", V2/V4).
kind: sequence_pooling
_target_: repro.models.SequencePoolingClassifier   # the network; the keys below that it takes are its hyperparameters
pretrained: false
weights_path: null
mlp_dropout: 0.1
pooling: mean              # mean (paper) | max | last
pool_over: padded          # padded: the 11 padded steps (official) | real: only the N+1 real frames
