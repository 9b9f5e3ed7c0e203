# Single-image classifier (Supplementary "Baseline models", V1/V3).
kind: single_image
_target_: repro.models.SingleImageClassifier   # the network; the keys below that it takes are its hyperparameters
pretrained: false
weights_path: null
mlp_dropout: 0.1
frames_mode: final         # final: the final image of each sequence (paper) | all_padded: every padded frame (official) | all_real: every real frame (V0)
